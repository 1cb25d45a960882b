"""What a learning-benchmark run does: tasks, demonstrations, policies and their budgets.

Two presets: ``cpu`` takes about 30 minutes on 2 idle cores (object tasks only; ACT and
Diffusion Policy trained briefly, on the grasp task only), ``gpu`` is the full study
(``--policy.device=cuda``: more demonstrations, longer training, every policy on every task).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from dexhand.tasks import OBJECT_TASKS, check_task


@dataclass(frozen=True)
class PolicyRun:
    """One policy trained with ``lerobot-train``: a train preset and its budget."""

    name: str  # the column in the results ("dexbc", "act", "diffusion")
    preset: str  # configs/train/<preset>.yaml
    steps: int  # on the preset's ``demos`` demonstrations
    batch_size: int
    options: tuple[str, ...] = ()  # extra lerobot-train options, "--key=value"
    tasks: tuple[str, ...] | None = None  # None: every task of the run
    # True: a run on fewer demonstrations trains proportionally fewer steps, so that every run
    # makes as many passes over its data (the curve's points and the teleop comparison).
    steps_follow_demos: bool = False


# dexbc sees the camera at half resolution on a CPU (image_downsample=2: about 3x faster); the
# loader stays in the training process (the train presets' num_workers: 0; a worker process
# made a step 6x slower on 2 cores).
_DEXBC_CPU = ("--policy.image_downsample=2", "--policy.image_shift_pad=2", "--num_workers=0")
# On a GPU the loader needs its own processes.
_GPU_LOADER = ("--num_workers=4",)


def _dexbc(steps: int, options: tuple[str, ...]) -> PolicyRun:
    """dexbc at batch 64, ``steps`` on the preset's demos and in proportion on fewer."""
    return PolicyRun("dexbc", "dexbc", steps, 64, options, steps_follow_demos=True)


@dataclass(frozen=True)
class LearningPreset:
    """A benchmark run; every count is per task unless it says otherwise."""

    name: str
    tasks: tuple[str, ...]
    demos: int  # expert demonstrations recorded per task
    eval_episodes: int  # lerobot-eval episodes per task and policy (and for expert, blind)
    policies: tuple[PolicyRun, ...]
    # The demonstrations-from-the-gesture-teleoperator comparison: this many episodes of
    # ``curve_task`` recorded through dexhand_gesture, trained with ``curve_policy``, against
    # the curve's point of as many expert demonstrations (so it must be one of curve_demos).
    gesture_demos: int
    curve_task: str = "grasp_hold"
    curve_policy: str = "dexbc"
    curve_demos: tuple[int, ...] = (10, 25, 50)
    camera: str = "palm"  # the close-up of the palm: the object at 3x the pixels of "front"
    teleop: str = "expert"  # who records the main demonstrations: "expert" or "gesture"
    device: str = "cpu"
    record_seed: int = 0  # scene seeds of the recordings: record_seed + episode index
    eval_seed: int = 1000  # lerobot-eval seeds eval_seed .. eval_seed + episodes - 1
    episode_s: float = 5.0
    record_workers: int = 1  # processes sharing each recording (sharded, merged by LeRobot)
    extra_train: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        for task in self.tasks:
            check_task(task)
        if self.curve_task not in self.tasks:
            raise ValueError(f"curve task {self.curve_task!r} is not among {self.tasks}")
        if self.demos < 1 or self.eval_episodes < 1:
            raise ValueError("demos and eval_episodes must be >= 1")
        if any(n < 1 or n > self.demos for n in self.curve_demos):
            raise ValueError(f"curve points {self.curve_demos} must lie in [1, demos={self.demos}]")
        if self.record_seed + self.demos > self.eval_seed:
            raise ValueError("recording seeds overlap the evaluation seeds")
        if self.gesture_demos and self.gesture_demos not in self.curve_demos:
            raise ValueError(
                f"gesture_demos={self.gesture_demos} must be a curve point {self.curve_demos} "
                "(the comparison's expert side)"
            )
        if self.curve_policy not in {p.name for p in self.policies}:
            raise ValueError(f"curve policy {self.curve_policy!r} is not trained in this preset")

    @property
    def curve_run(self) -> PolicyRun:
        """The policy of the demonstrations curve and of the teleop comparison."""
        return next(r for r in self.policies if r.name == self.curve_policy)

    def recorded_demos(self, teleop: str) -> int:
        """Demonstrations recorded per task with ``teleop`` (the comparison's gesture set is
        ``gesture_demos`` long unless the gesture teleop records the main ones)."""
        # "gesture_filtered" (its successful episodes) trains on the budget of the whole set
        comparison_set = teleop in ("gesture", "gesture_filtered") and self.teleop != "gesture"
        return self.gesture_demos if comparison_set else self.demos

    def train_steps(self, run: PolicyRun, demos: int) -> int:
        """``run``'s steps on ``demos`` demonstrations (its ``steps`` are for ``self.demos``)."""
        if not run.steps_follow_demos:
            return run.steps
        return max(1, round(run.steps * demos / self.demos))

    def policy_tasks(self, run: PolicyRun) -> tuple[str, ...]:
        return self.tasks if run.tasks is None else tuple(t for t in run.tasks if t in self.tasks)

    def with_overrides(self, **changes: object) -> LearningPreset:
        return replace(self, **changes)


PRESETS: dict[str, LearningPreset] = {
    "cpu": LearningPreset(
        name="cpu",
        tasks=OBJECT_TASKS,
        demos=100,
        eval_episodes=50,
        policies=(
            # 8000 steps on 100 demos (about 16 min on 2 cores): 82 % / 80 % / 86 % on three
            # held-out seed sets of grasp_hold, against 80 % / 72 % / 72 % for 4000 steps.
            # Fewer demos, proportionally fewer steps: 25 / 50 demos train 2000 / 4000.
            _dexbc(8000, _DEXBC_CPU),
            PolicyRun("act", "act", steps=600, batch_size=8, tasks=("grasp_hold",)),
            PolicyRun("diffusion", "diffusion", steps=600, batch_size=8, tasks=("grasp_hold",)),
        ),
        gesture_demos=50,
        curve_demos=(25, 50, 100),
        record_workers=2,
    ),
    "gpu": LearningPreset(
        name="gpu",
        tasks=OBJECT_TASKS,
        demos=100,
        eval_episodes=100,
        policies=(
            _dexbc(10_000, _GPU_LOADER),
            PolicyRun("act", "act", steps=20_000, batch_size=32, options=_GPU_LOADER),
            PolicyRun("diffusion", "diffusion", steps=20_000, batch_size=32, options=_GPU_LOADER),
        ),
        gesture_demos=100,
        curve_demos=(10, 25, 50, 100),
        device="cuda",
        record_workers=8,
    ),
    # The few-minute run of `dexhand demo` and of the tests: the same stages, tiny budgets.
    # `dexhand demo`'s object task: a few minutes of recording and training. The demonstrations
    # come from the scripted-expert teleoperator: it plans in about a second, where the scene
    # operator rehearses for 2-60 s per episode (the gesture path is the benchmark's comparison).
    "demo": LearningPreset(
        name="demo",
        tasks=("grasp_hold",),
        demos=20,
        eval_episodes=20,
        policies=(PolicyRun("dexbc", "dexbc", steps=800, batch_size=64, options=_DEXBC_CPU),),
        gesture_demos=0,
        curve_demos=(20,),
    ),
    "smoke": LearningPreset(
        name="smoke",
        tasks=("grasp_hold",),
        demos=2,
        eval_episodes=2,
        policies=(
            PolicyRun(
                "dexbc",
                "dexbc",
                steps=4,
                batch_size=8,
                options=("--policy.image_downsample=2", "--num_workers=0"),
            ),
        ),
        gesture_demos=0,
        curve_demos=(1, 2),
        episode_s=3.0,  # the turn ends at 2 s: a demonstration that can succeed
    ),
}


def get_preset(name: str) -> LearningPreset:
    if name not in PRESETS:
        raise ValueError(f"unknown learning preset {name!r}; presets are {sorted(PRESETS)}")
    return PRESETS[name]
