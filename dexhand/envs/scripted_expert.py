"""The scripted expert of every task: one demonstrator that ramps to a task's target pose.

The pinch and ``hold_cube`` targets come from :mod:`dexhand.envs.experts`; an object task's
plan from :mod:`dexhand.envs.object_experts` (it depends on the object drawn).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dexhand.envs.experts import expert_trajectory, task_goal
from dexhand.envs.object_experts import ObjectExpert
from dexhand.robots.model.hand_config import HandConfig, load_hand_config
from dexhand.tasks import get_task


class ScriptedExpert:
    """A demonstrator: ramps from the first observed pose to the task's target pose, then holds.

    For an object task (``grasp_hold``, ``pinch_object``) the target depends on the object the
    observation shows: the plan is made by :class:`~.object_experts.ObjectExpert`.
    ``expert(obs) -> action`` (degrees, float32); call ``reset()`` at each episode start.
    """

    def __init__(self, task: str, hand: HandConfig | None = None, ramp_steps: int = 20):
        self.task = task
        self.hand = hand or load_hand_config()
        self.ramp_steps = max(1, ramp_steps)
        self._object = None
        if get_task(task).scene in ("grasp", "pinch"):
            self._object = ObjectExpert(task, self.hand)
            self.goal = None
        else:
            self.goal = task_goal(task, self.hand)
        self.reset()

    def reset(self) -> None:
        self._plan: np.ndarray | None = None
        self._step = 0
        if self._object is not None:
            self._object.reset()

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        if self._object is not None:
            return self._object(obs)
        if self._plan is None:
            start = np.asarray(obs["agent_pos"], dtype=float)
            self._plan = expert_trajectory(
                self.task, self.ramp_steps, start, self.ramp_steps, self.hand
            )
        action = self._plan[min(self._step, len(self._plan) - 1)]
        self._step += 1
        return action.astype(np.float32)
