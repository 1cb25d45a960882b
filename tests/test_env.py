"""The ``dexhand`` task suite: success metrics, the scripted expert and the LeRobot wiring."""

from __future__ import annotations

from dataclasses import dataclass

import draccus
import gymnasium as gym
import numpy as np
import pytest
import torch
from lerobot.envs import EnvConfig, env_to_policy_features, make_env
from lerobot.processor import PolicyProcessorPipeline
from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from dexhand.lerobot_ext.env import (
    ENV_STATE_DIM,
    EPISODE_STEPS,
    HOLD_STEPS,
    PINCH_TASKS,
    TASKS,
    DexHandEnv,
    DexHandEnvConfig,
    ScriptedExpert,
    expert_trajectory,
    gym_id,
    pinch_pose,
    thumb_gaps,
)


def _run(env: gym.Env, act, seed: int = 0) -> tuple[bool, int, dict]:
    """One episode; (ever succeeded, steps taken, last info)."""
    obs, info = env.reset(seed=seed)
    success, steps = False, 0
    while True:
        obs, _, terminated, truncated, info = env.step(act(obs))
        steps += 1
        success |= info["is_success"]
        if terminated or truncated:
            return success, steps, info


@pytest.fixture(scope="module")
def envs():
    made = {task: gym.make(gym_id(task)) for task in TASKS}
    yield made
    for env in made.values():
        env.close()


@pytest.mark.parametrize("task", TASKS)
def test_scripted_expert_succeeds_and_open_hand_fails(envs, task):
    env = envs[task]
    expert = ScriptedExpert(task, env.unwrapped.hand)
    success, steps, _ = _run(env, expert)
    assert success and steps < EPISODE_STEPS  # terminated on success, not timed out
    if task in PINCH_TASKS:
        assert env.unwrapped.pinch_distance() < 0.012
    else:
        assert env.unwrapped.cube_drift() < 0.02
    success, steps, _ = _run(env, lambda obs: np.zeros(16, np.float32))
    assert not success and steps == EPISODE_STEPS  # the episode times out
    if task == "hold_cube":
        assert env.unwrapped.cube_drift() > 0.1  # dropped by the open hand


def test_pinch_is_finger_specific(envs):
    """The index pinch does not count for the middle task (the paper's wrong-finger error)."""
    env = envs["pinch_middle"]
    success, _, _ = _run(env, ScriptedExpert("pinch_index", env.unwrapped.hand))
    assert not success


def test_success_needs_the_pinch_held(hand_config):
    env = DexHandEnv("pinch_ring", init_noise_deg=0.0)
    goal = pinch_pose(hand_config, "ring")
    obs, _ = env.reset(seed=0)
    made_at = None
    for step in range(1, 60):
        obs, _, terminated, _, info = env.step(goal)  # step-limited jump to the pinch
        if made_at is None and env.unwrapped.pinch_distance() <= 0.02:
            made_at = step
        if terminated:
            break
    assert info["is_success"] and step == made_at + HOLD_STEPS - 1
    env.close()


def test_pinch_poses_close_the_gap_in_kinematics(hand_config):
    assert max(thumb_gaps(np.zeros(16), hand_config).values()) > 0.25  # open hand: far apart
    for finger in PINCH_TASKS.values():
        q = pinch_pose(hand_config, finger)
        assert np.all(q >= np.degrees(hand_config.lower) - 1e-6)
        assert np.all(q <= np.degrees(hand_config.upper) + 1e-6)
        gaps = thumb_gaps(q, hand_config)
        assert gaps[finger] < 0.0025  # solved to within the 2 mm gap
        assert min(g for f, g in gaps.items() if f != finger) > 0.05  # only that finger


def test_expert_trajectory_ramps_then_holds(hand_config):
    traj = expert_trajectory("pinch_index", n_steps=40, ramp_steps=20)
    goal = pinch_pose(hand_config, "index")
    assert traj.shape == (40, 16)
    assert np.allclose(traj[19:], goal)  # reached at the end of the ramp, then held
    assert np.all(np.abs(np.diff(traj, axis=0)).max(axis=0) < 10.0)  # smooth: < 10 deg/step
    assert np.abs(traj[0]).max() < 1.0  # starts at the open hand
    with pytest.raises(ValueError, match="unknown dexhand task"):
        expert_trajectory("wave")
    with pytest.raises(ValueError, match="start_deg"):
        expert_trajectory("pinch_index", start_deg=np.zeros(3))


def test_observations_and_safety(envs):
    env = envs["pinch_index"]
    obs, _ = env.reset(seed=5)
    assert env.observation_space.contains(obs)
    assert obs["agent_pos"].shape == (16,) and obs["environment_state"].shape == (ENV_STATE_DIM,)
    assert np.abs(obs["agent_pos"]).max() <= 2.0 + 1e-3  # the open hand with 2 deg noise
    lower = env.unwrapped.lower_deg
    for _ in range(20):
        obs, *_ = env.step(np.full(16, -500.0, np.float32))
    assert np.all(obs["agent_pos"] >= lower - 0.5)  # clamped to the joint limits
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.full(16, np.nan))
    with pytest.raises(ValueError, match="16 joint targets"):
        env.step(np.zeros(5))


def test_reset_is_seeded(envs):
    env = envs["hold_cube"]
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=11)
    c, _ = env.reset(seed=12)
    assert np.array_equal(a["agent_pos"], b["agent_pos"])
    assert np.array_equal(a["environment_state"], b["environment_state"])
    assert not np.array_equal(a["agent_pos"], c["agent_pos"])


def test_pixels_and_render():
    env = DexHandEnv("pinch_index", obs_type="pixels_agent_pos")
    obs, _ = env.reset(seed=0)
    img = obs["pixels"]["front"]
    assert img.shape == (96, 128, 3) and img.dtype == np.uint8 and img.std() > 5
    assert env.render().shape == (240, 320, 3)
    env.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"task": "pinch_thumb"}, "unknown dexhand task"),
        ({"task": ""}, "--env.task is required"),
        ({"obs_type": "pixels"}, "obs_type"),
        ({"fps": 50}, "30 Hz"),
    ],
)
def test_bad_env_config_is_a_clear_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DexHandEnvConfig(**kwargs)


def test_cli_parses_env_type_and_features():
    @dataclass
    class Wrapper:
        env: EnvConfig

    cfg = draccus.parse(Wrapper, args=["--env.type=dexhand", "--env.task=pinch_ring"]).env
    assert isinstance(cfg, DexHandEnvConfig) and cfg.tasks == ["pinch_ring"]
    features = env_to_policy_features(cfg)
    assert features[OBS_STATE].shape == (16,) and features[ACTION].shape == (16,)
    assert features[OBS_ENV_STATE].shape == (ENV_STATE_DIM,)
    pixels = env_to_policy_features(DexHandEnvConfig(obs_type="pixels_agent_pos"))
    assert pixels[f"{OBS_IMAGES}.front"].shape == (3, 96, 128)  # channel first for policies


class _ExpertPolicy(torch.nn.Module):
    """The scripted pinch as a batched policy, for lerobot's own rollout loop."""

    def __init__(self, task: str):
        super().__init__()
        self.task, self.plan, self.step = task, None, 0

    def reset(self):
        self.plan, self.step = None, 0

    def select_action(self, batch: dict) -> torch.Tensor:
        if self.plan is None:
            starts = batch[OBS_STATE].numpy()
            self.plan = np.stack([expert_trajectory(self.task, 20, s) for s in starts], axis=1)
        action = self.plan[min(self.step, 19)]
        self.step += 1
        return torch.from_numpy(action).float()


def test_lerobot_make_env_and_rollout():
    """make_env builds one suite per task; lerobot-eval's own rollout loop reads is_success."""
    try:  # lerobot-eval's module imports LeRobotDataset, which needs lerobot's "dataset" extra
        from lerobot.scripts.lerobot_eval import rollout
    except ImportError as err:
        pytest.skip(f"lerobot-eval cannot be imported here: {err}")
    cfg = DexHandEnvConfig(task="pinch_index,pinch_middle")
    suites = make_env(cfg, n_envs=2)
    assert set(suites) == {"pinch_index", "pinch_middle"}
    identity = PolicyProcessorPipeline(steps=[])
    post = PolicyProcessorPipeline(
        steps=[], to_transition=policy_action_to_transition, to_output=transition_to_policy_action
    )
    try:
        for task, by_id in suites.items():
            vec = by_id[0]
            assert vec.num_envs == 2 and list(vec.call("task")) == [task, task]
            out = rollout(vec, _ExpertPolicy(task), identity, identity, identity, post,
                          seeds=[0, 1])  # fmt: skip
            assert out["success"].any(dim=1).all()  # both envs succeeded
            assert out["done"][:, -1].all() and out["action"].shape[-1] == 16
    finally:
        for by_id in suites.values():
            by_id[0].close()
