"""How a ``dexhand_sim`` episode ended: the env's success rule, tick by tick, recorded.

A recording of an object task keeps, per frame, ``next.success``: whether the task's success
rule (:func:`task_met` held for the task's ``hold_steps``, the
env's ``is_success``) holds after that frame's action. A per-frame feature, not episode
metadata: LeRobot's own tools (resume, merge, delete_episodes, split) carry every feature
column through, while extra episode metadata is theirs to rewrite; the name and the ``next.``
prefix are the gym datasets' on the Hub (``next.reward``, ``next.success``, ``next.done``). An
episode succeeded when any of its frames did (lerobot-eval's rule for ``is_success``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dexhand.robots.sim.objects import ObjectScene, SceneObject, turn_fraction
from dexhand.tasks import THUMB, get_task

SUCCESS = "next.success"
FEATURES: dict[str, dict[str, Any]] = {SUCCESS: {"dtype": "bool", "shape": (1,), "names": None}}


def task_met(
    obj: SceneObject, step: int, drift: float, touching: set[str], success_m: float
) -> bool:
    """The object tasks' condition at tick ``step`` (held for the task's ``hold_steps``, the
    episode succeeds): the hand has turned over, the object is still within ``success_m`` of
    where the episode put it, and a pinched object is touched by its finger and the thumb only.
    The env's rule and the recorded outcome of ``dexhand_sim``: one function."""
    if turn_fraction(step) < 1.0 or drift > success_m:
        return False
    return obj.finger is None or touching == {obj.finger, THUMB}


class EpisodeOutcome:
    """The success rule of one object task over the ticks of an episode."""

    def __init__(self, task: str) -> None:
        spec = get_task(task)
        self.success_m, self.hold_steps = spec.success_m, spec.hold_steps
        self.held = 0  # consecutive ticks the condition has held

    def start(self) -> None:
        self.held = 0

    def update(self, scene: ObjectScene, obj: SceneObject, step: int) -> None:
        """After tick ``step`` of the episode."""
        met = task_met(obj, step, scene.drift(), scene.touching(), self.success_m)
        self.held = self.held + 1 if met else 0

    @property
    def success(self) -> bool:
        return self.held >= self.hold_steps

    def frame(self) -> dict[str, np.ndarray]:
        """This frame's recorded outcome."""
        return {SUCCESS: np.array([self.success])}
