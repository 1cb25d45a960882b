"""The task registry: every DexHand task name, what it asks, and when it counts as done.

The one place task names are written. The gym env (:mod:`dexhand.envs`), the CLI
(``dexhand record`` help, ``dexhand eval``, ``dexhand demo``), the scripted experts and the
benchmarks read it. Plain Python only (no numpy, MuJoCo or lerobot), so a command's ``--help``
can read it without importing the simulator.

* ``pinch_index``, ``pinch_middle``, ``pinch_ring``: from an open hand, bring that finger's tip
  and the thumb tip within ``PINCH_THRESHOLD_M`` (20 mm: a little more than one capsule
  diameter, so a side-by-side touch counts; the tip sites are the distal links' end points,
  one capsule radius beyond the capsules) while no other fingertip is that close to the thumb
  tip (a pinch that also takes a neighbour is the paper's ambiguous-gesture error), for
  ``HOLD_STEPS`` consecutive steps.
* ``hold_cube``: a 40 mm cube rests on the upturned palm; after ``FLIP_START`` steps the hand
  turns over in ``FLIP_STEPS`` steps. Success: the cube is within ``HOLD_RADIUS_M`` of where
  it started for ``HOLD_STEPS`` steps after the turn.
* ``grasp_hold``: an object drawn per episode (a cube, a ball or a lying cylinder, 30-60 mm,
  anywhere on the upturned palm clear of the thumb's base: :mod:`dexhand.robots.sim.objects`)
  must be grasped before the same turn. Success: its centre within ``GRASP_DRIFT_M`` of where
  it started for ``HOLD_STEPS`` steps after the turn. Which fingers reach it, how far they curl
  and where they press depend on its shape, size and place.
* ``pinch_object``: a 10-25 mm cube is held out to the hand near one of three places, each
  calling for one finger (index, middle, ring); it is let go when the turn starts. Success, for
  ``HOLD_STEPS`` steps after the turn: within ``PINCH_DRIFT_M`` of where it was held, touched
  by the thumb and the called finger and by no other finger.
"""

from __future__ import annotations

from dataclasses import dataclass

FPS = 30  # control rate of the env and of the recordings, Hz
EPISODE_STEPS = 150  # time limit: 5 s at 30 Hz
PINCH_THRESHOLD_M = 0.020
HOLD_RADIUS_M = 0.04
GRASP_DRIFT_M = 0.020
PINCH_DRIFT_M = 0.015
HOLD_STEPS = 10
FLIP_START = 45
FLIP_STEPS = 15
THUMB = "thumb"  # the chain every pinch closes against


@dataclass(frozen=True)
class Task:
    """One task: its name, the text recorded with its episodes, and its success rule."""

    name: str
    description: str
    # The finger that pinches against the thumb; None for a task that is not a pinch.
    finger: str | None
    # Success distance (m): the fingertip-to-thumb-tip gap of a pinch, the cube's drift.
    success_m: float
    # Consecutive steps the success condition must hold.
    hold_steps: int = HOLD_STEPS
    # What the scene adds: None (the hand alone), "cube" (hold_cube's cube), "grasp" or
    # "pinch" (an object drawn per episode: dexhand.robots.sim.objects.sample_object).
    scene: str | None = None

    @property
    def is_pinch(self) -> bool:
        return self.finger is not None


def _pinch(finger: str) -> Task:
    text = f"Pinch the {finger} fingertip and the thumb tip together and hold."
    return Task(f"pinch_{finger}", text, finger, PINCH_THRESHOLD_M)


REGISTRY: dict[str, Task] = {
    t.name: t
    for t in (
        _pinch("index"),
        _pinch("middle"),
        _pinch("ring"),
        Task(
            "hold_cube",
            "Grasp the cube on the palm and keep holding it while the hand turns over.",
            None,
            HOLD_RADIUS_M,
            scene="cube",
        ),
        Task(
            "grasp_hold",
            "Grasp the object on the palm and keep holding it while the hand turns over.",
            None,
            GRASP_DRIFT_M,
            scene="grasp",
        ),
        Task(
            "pinch_object",
            "Pinch the small cube between the thumb and the finger its place calls for, and hold "
            "it while the hand turns over.",
            None,
            PINCH_DRIFT_M,
            scene="pinch",
        ),
    )
}
TASKS: tuple[str, ...] = tuple(REGISTRY)  # the order of the env state's task one-hot
PINCH_TASKS: dict[str, str] = {n: t.finger for n, t in REGISTRY.items() if t.finger is not None}
PINCH_TASK_NAMES: tuple[str, ...] = tuple(PINCH_TASKS)
TASK_DESCRIPTIONS: dict[str, str] = {n: t.description for n, t in REGISTRY.items()}
# Tasks whose object is drawn per episode (seeded): the env state carries it (32 numbers).
OBJECT_TASKS: tuple[str, ...] = tuple(
    n for n, t in REGISTRY.items() if t.scene in ("grasp", "pinch")
)


def get_task(name: str) -> Task:
    """The registered task ``name``; a ValueError listing the tasks otherwise."""
    if name not in REGISTRY:
        raise ValueError(f"unknown dexhand task {name!r}; tasks are {list(TASKS)}")
    return REGISTRY[name]


def check_task(name: str) -> None:
    get_task(name)
