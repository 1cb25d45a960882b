"""The task registry: every DexHand task name, what it asks, and when it counts as done.

The one place task names are written. The gym env (:mod:`dexhand.lerobot_ext.env`), the CLI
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
"""

from __future__ import annotations

from dataclasses import dataclass

FPS = 30  # control rate of the env and of the recordings, Hz
EPISODE_STEPS = 150  # time limit: 5 s at 30 Hz
PINCH_THRESHOLD_M = 0.020
HOLD_RADIUS_M = 0.04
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
        ),
    )
}
TASKS: tuple[str, ...] = tuple(REGISTRY)  # the order of the env state's task one-hot
PINCH_TASKS: dict[str, str] = {n: t.finger for n, t in REGISTRY.items() if t.finger is not None}
PINCH_TASK_NAMES: tuple[str, ...] = tuple(PINCH_TASKS)
TASK_DESCRIPTIONS: dict[str, str] = {n: t.description for n, t in REGISTRY.items()}


def get_task(name: str) -> Task:
    """The registered task ``name``; a ValueError listing the tasks otherwise."""
    if name not in REGISTRY:
        raise ValueError(f"unknown dexhand task {name!r}; tasks are {list(TASKS)}")
    return REGISTRY[name]


def check_task(name: str) -> None:
    get_task(name)
