"""``--env.type=dexhand``: the LeRobot ``EnvConfig`` of the task suite (one suite per task)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from dexhand.envs.hand_env import ENV_STATE_DIM, env_state_dim, gym_id
from dexhand.robots.model.hand_config import load_hand_config
from dexhand.robots.safety import validate_options
from dexhand.robots.sim.sim_robot import CAMERAS, DEFAULT_CAMERA
from dexhand.tasks import EPISODE_STEPS, FPS, TASKS, check_task

# The module lerobot imports when a gym id is missing (EnvConfig.create_envs): importing it
# registers DexHand/<task>-v0 for every task.
GYM_PACKAGE = "dexhand.envs"


def _joint_features(hand_config: str | Path | None) -> dict[str, PolicyFeature]:
    n = len(load_hand_config(hand_config).joint_names)
    return {
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(n,)),
        "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(n,)),
    }


def _default_features() -> dict[str, PolicyFeature]:
    env_state = PolicyFeature(type=FeatureType.ENV, shape=(ENV_STATE_DIM,))
    return {**_joint_features(None), "environment_state": env_state}


@EnvConfig.register_subclass("dexhand")
@dataclass
class DexHandEnvConfig(EnvConfig):
    """``--env.type=dexhand --env.task=pinch_index`` (or several tasks, comma-separated)."""

    task: str | None = "pinch_index"
    fps: int = FPS
    episode_length: int = EPISODE_STEPS
    obs_type: str = "state"
    render_mode: str = "rgb_array"
    observation_width: int = 128
    observation_height: int = 96
    visualization_width: int = 320
    visualization_height: int = 240
    hand_config: Path | None = None
    # Safety (dexhand.robots.safety): degrees per step, from the present position by default.
    max_relative_target: float | None = 20.0
    step_reference: str = "present_position"
    init_noise_deg: float = 2.0
    terminate_on_success: bool = True
    # The camera rendered into ``observation.images.<camera>`` with obs_type=pixels_agent_pos.
    camera: str = DEFAULT_CAMERA
    features: dict[str, PolicyFeature] = field(default_factory=_default_features)
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            "environment_state": OBS_ENV_STATE,
            **{f"pixels/{cam}": f"{OBS_IMAGES}.{cam}" for cam in CAMERAS},
        }
    )

    def __post_init__(self):
        if not self.tasks:
            raise ValueError(f"--env.task is required; tasks are {list(TASKS)}")
        for task in self.tasks:
            check_task(task)
        dims = {env_state_dim(t) for t in self.tasks}
        if len(dims) > 1:  # one policy input shape per run
            raise ValueError(
                f"tasks {self.tasks} have environment states of different sizes {sorted(dims)} "
                "(the object tasks carry their object): evaluate them in separate runs"
            )
        env_state = self.features.get("environment_state")
        if env_state is not None and env_state.shape != (dims.pop(),):
            shape = (env_state_dim(self.tasks[0]),)
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=shape)
        if self.fps != FPS:
            raise ValueError(f"the dexhand env runs at {FPS} Hz (its control rate), got {self.fps}")
        if self.episode_length < 1:
            raise ValueError(f"episode_length must be >= 1 step, got {self.episode_length}")
        validate_options(self.max_relative_target, self.step_reference, "env")
        if self.hand_config is not None:  # joint counts come from the chosen hand
            self.features.update(_joint_features(self.hand_config))
        if self.camera not in CAMERAS:
            raise ValueError(f"--env.camera must be one of {list(CAMERAS)}, got {self.camera!r}")
        if self.obs_type == "pixels_agent_pos":
            self.features[f"pixels/{self.camera}"] = PolicyFeature(
                type=FeatureType.VISUAL,
                shape=(self.observation_height, self.observation_width, 3),
            )
        elif self.obs_type != "state":
            raise ValueError(f"obs_type must be 'state' or 'pixels_agent_pos', got {self.obs_type}")

    @property
    def tasks(self) -> list[str]:
        return [t.strip() for t in (self.task or "").split(",") if t.strip()]

    @property
    def package_name(self) -> str:
        return GYM_PACKAGE

    @property
    def gym_id(self) -> str:
        return gym_id(self.tasks[0])

    @property
    def gym_kwargs(self) -> dict:
        return {
            "obs_type": self.obs_type,
            "render_mode": self.render_mode,
            "observation_width": self.observation_width,
            "observation_height": self.observation_height,
            "visualization_width": self.visualization_width,
            "visualization_height": self.visualization_height,
            "hand_config": self.hand_config,
            "max_relative_target": self.max_relative_target,
            "step_reference": self.step_reference,
            "init_noise_deg": self.init_noise_deg,
            "terminate_on_success": self.terminate_on_success,
            "camera": self.camera,
            "max_episode_steps": self.episode_length,
        }

    def create_envs(
        self, n_envs: int, use_async_envs: bool = False
    ) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        """One suite per task, so lerobot-eval reports the success rate of each task."""
        out: dict[str, dict[int, gym.vector.VectorEnv]] = {}
        for task in self.tasks:
            single = replace(self, task=task, features=dict(self.features))
            out[task] = EnvConfig.create_envs(single, n_envs, use_async_envs)[single.type]
        return out
