"""The scripted expert as a teleoperator: demonstrations of an object task by lerobot-record.

``DexHandExpert`` (``--teleop.type=dexhand_expert``) drives ``dexhand_sim`` with
``--robot.task=grasp_hold|pinch_object``. A teleoperator sees no robot in LeRobot's API, so
lerobot-record hands it the robot it drives (``bind_robot``, called by the recording patch of
:func:`dexhand.lerobot_compat.install_teleop_recording` at every ``record_loop``, before the
episode's clock starts). When the robot's episode is new (its ``episode_index`` changed: the sim
drew a new object) the env's :class:`~dexhand.envs.object_experts.ObjectExpert` plans
from the joint state and ``environment_state()``, the observation the env's expert gets; then
each call returns the plan's next targets as ``<joint>.pos`` degrees.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from lerobot.teleoperators import Teleoperator

from dexhand.people.config_expert_teleop import DexHandExpertConfig

__all__ = ["DexHandExpert", "DexHandExpertConfig"]


class DexHandExpert(Teleoperator):
    """Scripted-expert teleoperator; see the module docstring."""

    config_class = DexHandExpertConfig
    name = "dexhand_expert"

    def __init__(self, config: DexHandExpertConfig) -> None:
        super().__init__(config)
        self.config = config
        self.robot: Any = None
        self.expert: Any = None
        self._episode: int | None = None  # the robot episode the current plan is for
        self._connected = False

    def bind_robot(self, robot: Any) -> None:
        """The ``dexhand_sim`` robot to demonstrate on; it must have an object scene."""
        if not callable(getattr(robot, "environment_state", None)):
            raise ValueError(
                "teleop.type=dexhand_expert drives --robot.type=dexhand_sim only "
                f"(got a {type(robot).__name__})"
            )
        task = self.config.task or getattr(robot.config, "task", None)
        if task is None:
            raise ValueError(
                "teleop.type=dexhand_expert needs --robot.task=grasp_hold|pinch_object"
            )
        robot_task = getattr(robot.config, "task", None)
        if robot_task != task:
            raise ValueError(
                f"teleop.task={task} but the robot's scene is --robot.task={robot_task}"
            )
        if self.robot is not robot or self.expert is None or self.expert.task != task:
            from dexhand.envs.object_experts import ObjectExpert

            self.expert = ObjectExpert(task, hand=robot.hand)
            self._episode = None
        self.robot = robot
        if robot.is_connected and robot.scene_object is not None:
            # lerobot-record binds before an episode's clock starts: planning here loses no
            # frame on the wall clock (planning in the first get_action lost 13-59 of 60).
            self._begin_episode(robot)

    def _observation(self, robot: Any) -> dict[str, np.ndarray]:
        q = np.degrees(robot.sim.q).astype(np.float32)
        return {"agent_pos": q, "environment_state": robot.environment_state()}

    def _begin_episode(self, robot: Any) -> None:
        """A new robot episode (a new object): plan again from its first observation."""
        if self._episode != robot.episode_index:
            self.expert.reset()
            self._episode = robot.episode_index
            self.expert.prepare(self._observation(robot))

    # -- Teleoperator interface -------------------------------------------------------------
    @property
    def action_features(self) -> dict[str, type]:
        names = self.robot.joint_names if self.robot is not None else []
        return {f"{n}.pos": float for n in names}

    @property
    def feedback_features(self) -> dict[str, type]:
        return {}

    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def is_calibrated(self) -> bool:
        return True

    def connect(self, calibrate: bool = True) -> None:
        self._connected = True

    def calibrate(self) -> None:
        """Nothing to calibrate: the expert reads the simulation."""

    def configure(self) -> None:
        """Nothing to configure beyond the config."""

    def get_action(self) -> dict[str, float]:
        robot = self.robot
        if robot is None:
            raise RuntimeError("dexhand_expert has no robot: call bind_robot(robot) first")
        self._begin_episode(robot)
        action = self.expert(self._observation(robot))
        return {f"{n}.pos": float(v) for n, v in zip(robot.joint_names, action, strict=True)}

    def send_feedback(self, feedback: dict[str, Any]) -> None:
        """A script takes no feedback."""

    def disconnect(self) -> None:
        self._connected = False
        self.robot = None
