"""The ``dexhand`` task suite: success metrics, the scripted expert and the LeRobot wiring."""

from __future__ import annotations

from dataclasses import dataclass

import draccus
import gymnasium as gym
import numpy as np
import pytest
import torch
from joint_limits import CLAMP_CASES, EXACT, LOWER, MID, STEP_DEG, UPPER
from lerobot.envs import EnvConfig, env_to_policy_features, make_env
from lerobot.processor import PolicyProcessorPipeline
from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from dexhand.envs import (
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

EPISODE_STEPS_SPEC = 150  # the documented time limit: 5 s at 30 Hz
ENV_STATE_DIM_SPEC = 24  # 4 fingertips x 3, task one-hot 4, cube position 3 and quaternion 4, turn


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
    assert success and steps < EPISODE_STEPS_SPEC  # terminated on success, not timed out
    if task in PINCH_TASKS:
        assert env.unwrapped.pinch_distance() < 0.012
    else:
        assert env.unwrapped.cube_drift() < 0.02
    success, steps, _ = _run(env, lambda obs: np.zeros(16, np.float32))
    assert not success and steps == EPISODE_STEPS_SPEC  # the episode times out
    if task == "hold_cube":
        assert env.unwrapped.cube_drift() > 0.1  # dropped by the open hand


# Pass/fail constants of the task suite, written here from its spec (the module docstring and
# SPEC.md), not imported: loosening the env must not loosen its test.
PINCH_M = 0.020  # a pinch is made at a thumb-to-fingertip gap of at most 20 mm ...
HOLD = 10  # ... and succeeds when made for 10 consecutive steps; hold_cube: the cube stays
TURN_DONE_STEP = 45 + 15  # within 40 mm of its start, counted once the turn (45-60) is done
TIP_ORDER = ("index", "middle", "ring", "thumb")  # HandSim.tips() rows, servo-ID chain order
THUMB_TIP = np.array([0.030, 0.050, 0.120])  # an arbitrary place in the palm frame (m)
FAR_M = 0.060


def _unit(*v: float) -> np.ndarray:
    v = np.array(v, dtype=float)
    return v / np.linalg.norm(v)


# A different direction per fingertip, none along an axis: the gaps are Euclidean distances.
DIRECTIONS = {"index": _unit(2, -1, 2), "middle": _unit(-1, 2, 2), "ring": _unit(2, 2, -1)}


def _tips(gaps_m: dict[str, float]) -> np.ndarray:
    """Fingertip positions (4, 3) with each finger's tip ``gaps_m[finger]`` from the thumb tip."""
    rows = [THUMB_TIP + gaps_m.get(f, FAR_M) * DIRECTIONS[f] for f in TIP_ORDER[:3]]
    return np.stack([*rows, THUMB_TIP])


class _PlacedTips:
    """Stands in for ``env.sim.tips``: the env's pinch test then sees exactly these positions
    (the physics still runs; only where the fingertips are is decided by the test)."""

    def __init__(self, env: DexHandEnv, gaps_m: dict[str, float]):
        self.tips = _tips(gaps_m)
        env.sim.tips = self

    def __call__(self) -> np.ndarray:
        return self.tips.copy()


def _first_success(env: DexHandEnv, n_steps: int, before_step=None) -> int | None:
    """Step the open hand ``n_steps`` times; the first step (1-based) reporting success."""
    hold_still = np.zeros(16, np.float32)
    for step in range(1, n_steps + 1):
        if before_step is not None:
            before_step(step)
        _, _, terminated, _, info = env.step(hold_still)
        assert terminated == info["is_success"]  # terminate_on_success
        if info["is_success"]:
            return step
    return None


@pytest.fixture(scope="module")
def pinch_envs():
    made = {task: DexHandEnv(task, init_noise_deg=0.0) for task in PINCH_TASKS}
    yield made
    for env in made.values():
        env.close()


@pytest.mark.parametrize("task", PINCH_TASKS)
@pytest.mark.parametrize(
    "target_mm, others_mm, succeeds",
    [
        (19.0, (60.0, 60.0), True),  # inside the 20 mm threshold
        (21.0, (60.0, 60.0), False),  # just outside it
        (5.0, (19.0, 60.0), False),  # a second fingertip within 20 mm: ambiguous gesture
        (5.0, (60.0, 19.0), False),
        (5.0, (21.0, 21.0), True),  # both others just outside 20 mm
    ],
)
def test_pinch_truth_table_at_its_boundaries(pinch_envs, task, target_mm, others_mm, succeeds):
    """Success iff the task's fingertip is within 20 mm of the thumb tip and no other fingertip
    is, for 10 steps: exactly at step 10 when the tips are placed so from the first step."""
    env = pinch_envs[task]
    env.reset(seed=0)
    finger = PINCH_TASKS[task]
    others = [f for f in TIP_ORDER[:3] if f != finger]
    gaps = {finger: target_mm / 1000}
    gaps.update({f: g / 1000 for f, g in zip(others, others_mm, strict=True)})
    _PlacedTips(env, gaps)
    assert env.pinch_distance() == pytest.approx(target_mm / 1000, abs=1e-12)
    assert np.allclose(env.other_distances(), np.array(others_mm) / 1000, atol=1e-12)
    assert _first_success(env, HOLD + 5) == (HOLD if succeeds else None)


def test_pinch_is_finger_specific(pinch_envs):
    """The paper's wrong-finger errors: the index pinch does not count for the middle task, and
    a middle pinch that also takes the index (within 20 mm of the thumb) does not count."""
    env = pinch_envs["pinch_middle"]
    env.reset(seed=0)
    _PlacedTips(env, {"index": 0.005})  # the index pinch, middle far
    assert _first_success(env, HOLD + 5) is None
    env.reset(seed=0)
    _PlacedTips(env, {"middle": 0.005, "index": 0.015})  # middle pinch taking the index too
    assert _first_success(env, HOLD + 5) is None
    env.reset(seed=0)
    _PlacedTips(env, {"middle": 0.005, "index": 0.025})  # a clean middle pinch
    assert _first_success(env, HOLD + 5) == HOLD


def test_index_pinch_in_the_middle_task_fails_in_the_physics(envs):
    env = envs["pinch_middle"]
    success, _, _ = _run(env, ScriptedExpert("pinch_index", env.unwrapped.hand))
    assert not success and env.unwrapped.pinch_distance() > 0.05


def test_success_needs_ten_consecutive_made_steps(pinch_envs):
    """9 steps made, 1 broken, 9 made: no success; the 10th consecutive made step succeeds."""
    env = pinch_envs["pinch_index"]
    env.reset(seed=0)
    placed = _PlacedTips(env, {})
    made, broken = _tips({"index": 0.010}), _tips({"index": 0.030})

    def schedule(step: int) -> None:
        placed.tips = broken if step == HOLD else made  # 1-9 made, 10 broken, 11 on made

    assert _first_success(env, 3 * HOLD, schedule) == 2 * HOLD  # the 10th of steps 11..20


def test_scripted_pinch_succeeds_ten_steps_after_it_is_made(hand_config):
    """In the physics: success comes at the 10th step with the pinch made."""
    env = DexHandEnv("pinch_ring", init_noise_deg=0.0)
    goal = pinch_pose(hand_config, "ring")
    env.reset(seed=0)
    made_at = None
    for step in range(1, 60):
        _, _, terminated, _, info = env.step(goal)  # step-limited jump to the pinch
        if made_at is None and env.pinch_distance() <= PINCH_M:
            made_at = step
        if terminated:
            break
    assert info["is_success"] and step == made_at + HOLD - 1
    env.close()


@pytest.mark.parametrize("drift_mm, succeeds", [(39.0, True), (41.0, False)])
def test_hold_cube_truth_table_at_its_boundaries(drift_mm, succeeds):
    """The cube counts as held within 40 mm of its start once the turn is done, for 10 steps:
    with the cube put 39 mm away from the first step on, success comes exactly at step 69."""
    env = DexHandEnv("hold_cube", init_noise_deg=0.0)
    env.reset(seed=0)
    start, quat = env._cube_pose()
    assert env.cube_drift() == 0.0
    placed = start + drift_mm / 1000 * _unit(1, -2, 2)
    env._cube_pose = lambda: (placed.copy(), quat.copy())  # where the test puts the cube
    assert env.cube_drift() == pytest.approx(drift_mm / 1000, abs=1e-12)
    expected = TURN_DONE_STEP + HOLD - 1 if succeeds else None
    assert _first_success(env, TURN_DONE_STEP + HOLD + 5) == expected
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
    assert obs["agent_pos"].shape == (16,) and obs["environment_state"].shape == (
        ENV_STATE_DIM_SPEC,
    )
    assert np.abs(obs["agent_pos"]).max() <= 2.0 + 1e-3  # the open hand with 2 deg noise
    with pytest.raises(ValueError, match="16 joint targets"):
        env.step(np.zeros(5))


def _step_sent(env: DexHandEnv, start_deg: np.ndarray, action_deg: np.ndarray) -> np.ndarray:
    """Put the hand at rest at ``start_deg``, step once; the joint targets the env applied."""
    env.reset(seed=0)
    env.sim.reset(np.radians(start_deg))
    assert np.allclose(np.degrees(env.sim.q), start_deg, atol=EXACT)
    env.step(action_deg.astype(np.float32))
    return np.degrees(env.sim.target)


@pytest.mark.parametrize("start, action, expected", CLAMP_CASES)
def test_action_is_clamped_to_limits_and_step_exactly(envs, start, action, expected):
    env = envs["pinch_index"].unwrapped
    assert env.max_relative_target == STEP_DEG  # the default is the documented 20 degrees
    assert env.step_reference == "present_position"  # ... from the present position
    sent = _step_sent(env, start, action)
    assert np.abs(sent - expected).max() <= EXACT


def test_step_limit_is_relative_to_the_present_position(envs):
    """Two steps toward a far target: the second is 20 degrees from where the hand is then,
    not from the previous target."""
    env = envs["pinch_index"].unwrapped
    _step_sent(env, MID, MID + 100)
    present = np.degrees(env.sim.q)
    assert np.abs(present - MID).max() > 1.0  # the hand moved toward the first target
    env.step((MID + 100).astype(np.float32))
    assert np.abs(np.degrees(env.sim.target) - (present + STEP_DEG)).max() <= EXACT


def test_step_from_the_previous_target_when_asked():
    """``step_reference="previous_goal"``: two steps toward a far target put the target 40
    degrees out, however far the hand got."""
    env = DexHandEnv("pinch_index", step_reference="previous_goal", init_noise_deg=0.0)
    try:
        _step_sent(env, MID, MID + 100)
        env.step((MID + 100).astype(np.float32))
        expected = np.minimum(MID + 2 * STEP_DEG, UPPER)
        assert np.abs(np.degrees(env.sim.target) - expected).max() <= EXACT
        assert np.abs(np.degrees(env.sim.q) - expected).max() > 1.0  # the hand lags behind
    finally:
        env.close()


def test_without_a_step_limit_only_the_joint_limits_clamp():
    env = DexHandEnv("pinch_index", max_relative_target=None, init_noise_deg=0.0)
    try:
        assert np.abs(_step_sent(env, MID, MID + 100) - np.minimum(MID + 100, UPPER)).max() <= EXACT
        assert np.abs(_step_sent(env, MID, LOWER - 1) - LOWER).max() <= EXACT
    finally:
        env.close()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_is_rejected_and_nothing_is_applied(envs, bad):
    env = envs["pinch_index"].unwrapped
    env.reset(seed=0)
    env.step(np.full(16, 5.0, np.float32))
    target, t = env.sim.target, env.sim.time
    action = np.full(16, 6.0)
    action[13] = bad  # one bad joint rejects the whole action
    with pytest.raises(ValueError, match=r"non-finite.*thumb_cmc_rot"):
        env.step(action)
    assert np.array_equal(env.sim.target, target) and env.sim.time == t  # not even a tick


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


def test_the_palm_camera_shows_the_object_larger_than_the_front_one():
    """Object pixels (where the rendering differs from the same scene without the object's
    colour: the object is the only saturated thing in view) in each camera."""
    counts = {}
    for camera in ("front", "palm"):
        env = DexHandEnv("grasp_hold", obs_type="pixels_agent_pos", camera=camera)
        obs, _ = env.reset(seed=3)
        img = obs["pixels"][camera].astype(int)
        assert set(obs["pixels"]) == {camera}
        saturation = img.max(axis=-1) - img.min(axis=-1)
        counts[camera] = int((saturation > 80).sum())
        env.close()
    assert counts["front"] >= 20
    assert counts["palm"] >= 6 * counts["front"], counts


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"task": "pinch_thumb"}, "unknown dexhand task"),
        ({"task": ""}, "--env.task is required"),
        ({"obs_type": "pixels"}, "obs_type"),
        ({"fps": 50}, "30 Hz"),
        ({"step_reference": "goal"}, "step_reference"),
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
    # The safety defaults reach the env lerobot builds: 20 degrees from the present position.
    assert cfg.gym_kwargs["max_relative_target"] == STEP_DEG
    assert cfg.gym_kwargs["step_reference"] == "present_position"
    features = env_to_policy_features(cfg)
    assert features[OBS_STATE].shape == (16,) and features[ACTION].shape == (16,)
    assert features[OBS_ENV_STATE].shape == (ENV_STATE_DIM_SPEC,)
    pixels = env_to_policy_features(DexHandEnvConfig(obs_type="pixels_agent_pos"))
    assert pixels[f"{OBS_IMAGES}.front"].shape == (3, 96, 128)  # channel first for policies
    palm = DexHandEnvConfig(obs_type="pixels_agent_pos", camera="palm")
    keys = {ACTION, OBS_STATE, OBS_ENV_STATE, f"{OBS_IMAGES}.palm"}
    assert set(env_to_policy_features(palm)) == keys
    assert palm.gym_kwargs["camera"] == "palm"
    with pytest.raises(ValueError, match="--env.camera must be one of"):
        DexHandEnvConfig(camera="top")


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
