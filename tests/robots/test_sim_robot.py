"""``dexhand_sim``: LeRobot robot contract, safety rules and tracking of commanded poses."""

from __future__ import annotations

import time
from dataclasses import dataclass

import draccus
import mujoco
import numpy as np
import pytest
from joint_limits import CLAMP_CASES, EXACT, LOWER, MID, STEP_DEG, UPPER
from lerobot.robots import RobotConfig
from lerobot.robots.utils import make_robot_from_config
from lerobot.utils.errors import DeviceNotConnectedError

from dexhand.robots.safety import safe_command
from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig

# The stated tracking tolerance (README, sim_robot.TRACKING_TOL_DEG): a pose reached by a
# contact-free move and held 0.5 s is followed to within 0.5 degrees on every joint. Written
# here so that loosening the code's constant does not loosen its test.
TRACKING_TOL_DEG = 0.5
TRACKING_SETTLE_S = 0.5


@pytest.fixture
def robot(tmp_path):
    r = DexHandSim(DexHandSimConfig(calibration_dir=tmp_path))
    r.connect()
    yield r
    if r.is_connected:
        r.disconnect()


def _keys(hand_config) -> list[str]:
    return [f"{n}.pos" for n in hand_config.joint_names]


def _pose(robot: DexHandSim) -> np.ndarray:
    obs = robot.get_observation()
    return np.array([obs[f"{n}.pos"] for n in robot.joint_names])


def _command(robot: DexHandSim, q_deg: np.ndarray) -> dict[str, float]:
    return robot.send_action(
        {f"{n}.pos": float(v) for n, v in zip(robot.joint_names, q_deg, strict=True)}
    )


def test_registered_and_built_by_lerobot(tmp_path):
    assert RobotConfig.get_choice_class("dexhand_sim") is DexHandSimConfig
    robot = make_robot_from_config(DexHandSimConfig(calibration_dir=tmp_path))
    assert isinstance(robot, DexHandSim)


def test_features_before_connect_match_the_hand(tmp_path, hand_config):
    robot = DexHandSim(DexHandSimConfig(calibration_dir=tmp_path))
    assert list(robot.action_features) == _keys(hand_config)  # servo-ID order
    assert list(robot.observation_features) == _keys(hand_config)
    assert robot.cameras == {}
    assert not robot.is_connected and robot.is_calibrated
    with pytest.raises(DeviceNotConnectedError):
        robot.get_observation()


def test_camera_is_an_image_feature(tmp_path):
    cfg = DexHandSimConfig(calibration_dir=tmp_path, camera="front", camera_width=64,
                           camera_height=48)  # fmt: skip
    robot = DexHandSim(cfg)
    assert robot.observation_features["front"] == (48, 64, 3)
    assert set(robot.cameras) == {"front"}
    robot.connect()
    try:
        img = robot.get_observation()["front"]
        assert img.shape == (48, 64, 3) and img.dtype == np.uint8
        assert img.std() > 5  # a real picture, not a blank frame
    finally:
        robot.disconnect()


def test_starts_open_and_holds_still(robot):
    assert np.allclose(_pose(robot), 0.0, atol=0.05)
    for _ in range(10):
        robot.send_action({})  # no keys: every joint keeps its target
    assert np.abs(_pose(robot)).max() < TRACKING_TOL_DEG


def _contact_free(robot: DexHandSim, start: np.ndarray, goal: np.ndarray) -> bool:
    """Whether the straight joint-space path start -> goal has no fingertip-fingertip contact
    (contact is real physics that blocks the motion, not a tracking error)."""
    data = mujoco.MjData(robot.sim.model)
    for s in np.linspace(0.0, 1.0, 21):
        data.qpos[robot.sim.qadr] = np.radians((1 - s) * start + s * goal)
        mujoco.mj_forward(robot.sim.model, data)
        if data.ncon:
            return False
    return True


def test_follows_commanded_poses_within_tolerance(robot):
    """Random poses across the whole range, reached by contact-free straight moves, each held
    TRACKING_SETTLE_S: every joint is then within TRACKING_TOL_DEG of its command."""
    rng = np.random.default_rng(3)
    ticks = round(TRACKING_SETTLE_S * robot.config.control_hz)
    errors, present = [], np.zeros(16)
    for goal in rng.uniform(robot.lower_deg, robot.upper_deg, (40, 16)):
        if len(errors) == 6:
            break
        if not _contact_free(robot, present, goal):
            continue
        for s in np.linspace(0.0, 1.0, 16)[1:]:  # a 0.5 s straight move, as teleop sends
            _command(robot, (1 - s) * present + s * goal)
        for _ in range(ticks):
            _command(robot, goal)
        present = _pose(robot)
        errors.append(np.abs(present - goal).max())
    assert len(errors) == 6
    assert max(errors) < TRACKING_TOL_DEG


def _sent(sent: dict[str, float], robot: DexHandSim) -> np.ndarray:
    return np.array([sent[f"{n}.pos"] for n in robot.joint_names])


def test_send_action_clamps_to_limits_and_returns_what_was_sent(robot):
    beyond = UPPER + 30.0
    sent = {}
    for _ in range(30):
        sent = _command(robot, beyond)
    assert np.abs(_sent(sent, robot) - UPPER).max() <= EXACT
    assert np.abs(np.degrees(robot.sim.target) - UPPER).max() <= EXACT  # what was applied
    assert np.abs(_pose(robot) - UPPER).max() < TRACKING_TOL_DEG


@pytest.mark.parametrize("start, action, expected", CLAMP_CASES)
def test_clamps_are_exact(robot, start, action, expected):
    assert robot.config.max_relative_target == STEP_DEG  # the documented default
    robot.reset(start)
    sent = _sent(_command(robot, action), robot)
    assert np.abs(sent - expected).max() <= EXACT
    assert np.abs(np.degrees(robot.sim.target) - expected).max() <= EXACT


def test_per_tick_step_limit_is_relative_to_the_present_position(robot):
    """dexhand_sim's step reference is the present position (the bus robot's is its previous
    goal): the second of two ticks toward a far target is 20 degrees from where the joint is."""
    name = robot.joint_names[0]  # index_mcp_flex, [-10, 100] degrees
    sent = robot.send_action({f"{name}.pos": 90.0})
    assert abs(sent[f"{name}.pos"] - STEP_DEG) <= EXACT  # present 0 + 20
    assert all(abs(v) <= EXACT for k, v in sent.items() if k != f"{name}.pos")
    present = _pose(robot)[0]
    assert 1.0 < present < STEP_DEG - 1.0  # one tick got it part of the way
    sent = robot.send_action({f"{name}.pos": 90.0})
    assert abs(sent[f"{name}.pos"] - (present + STEP_DEG)) <= EXACT


def test_step_from_the_previous_goal_when_asked(tmp_path):
    """``step_reference="previous_goal"``: the second of two ticks toward a far target is 20
    degrees from the first target, wherever the joint got to."""
    cfg = DexHandSimConfig(calibration_dir=tmp_path, step_reference="previous_goal")
    robot = DexHandSim(cfg)
    robot.connect()
    try:
        name = robot.joint_names[0]  # index_mcp_flex, [-10, 100] degrees
        for expected in (STEP_DEG, 2 * STEP_DEG, 3 * STEP_DEG):
            sent = robot.send_action({f"{name}.pos": 90.0})
            assert abs(sent[f"{name}.pos"] - expected) <= EXACT
        assert _pose(robot)[0] < 3 * STEP_DEG - 1.0  # the joint lags: not the reference
    finally:
        robot.disconnect()


def test_without_a_step_limit_only_the_joint_limits_clamp(tmp_path):
    robot = DexHandSim(DexHandSimConfig(calibration_dir=tmp_path, max_relative_target=None))
    robot.connect()
    try:
        assert (
            np.abs(_sent(_command(robot, MID + 100), robot) - np.minimum(MID + 100, UPPER)).max()
            <= EXACT
        )
        assert np.abs(_sent(_command(robot, LOWER - 1), robot) - LOWER).max() <= EXACT
    finally:
        robot.disconnect()


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_non_finite_action_is_rejected_and_nothing_is_sent(robot, bad):
    """dexhand_sim raises on NaN/inf (the bus robot holds that joint's goal instead): nothing
    is applied, not even the valid joints of the same action, and the physics does not tick."""
    robot.send_action({f"{robot.joint_names[2]}.pos": 10.0})
    target, t = robot.sim.target, robot.sim.time
    action = {f"{n}.pos": 5.0 for n in robot.joint_names}
    action["thumb_mcp.pos"] = bad
    with pytest.raises(ValueError, match=r"non-finite.*thumb_mcp"):
        robot.send_action(action)
    assert np.array_equal(robot.sim.target, target) and robot.sim.time == t


def test_missing_joints_keep_their_target(robot):
    """A joint missing from the action keeps the target it was last sent; the others move."""
    _command(robot, np.full(16, 10.0))
    missing = {robot.joint_names[1], "thumb_ip"}
    sent = robot.send_action({f"{n}.pos": 15.0 for n in robot.joint_names if n not in missing})
    for n in robot.joint_names:
        assert abs(sent[f"{n}.pos"] - (10.0 if n in missing else 15.0)) <= EXACT
    assert np.abs(np.degrees(robot.sim.target) - _sent(sent, robot)).max() <= EXACT


def test_bad_actions_are_rejected_and_nothing_is_sent(robot):
    key = f"{robot.joint_names[2]}.pos"
    robot.send_action({key: 10.0})
    before = robot.sim.target.copy()
    with pytest.raises(ValueError, match="not a number"):
        robot.send_action({key: "ten"})
    with pytest.raises(ValueError, match="unknown action keys"):
        robot.send_action({"index_mcp.pos": 1.0})
    assert np.array_equal(robot.sim.target, before)


def test_reset_and_disconnect(robot):
    robot.reset(np.full(16, 5.0))
    assert np.allclose(_pose(robot), np.clip(5.0, robot.lower_deg, robot.upper_deg), atol=1e-6)
    robot.disconnect()
    with pytest.raises(DeviceNotConnectedError):
        robot.send_action({})


def test_realtime_paces_to_the_wall_clock(tmp_path):
    robot = DexHandSim(DexHandSimConfig(calibration_dir=tmp_path, realtime=True, control_hz=50))
    robot.connect()
    try:
        start = time.perf_counter()
        for _ in range(10):
            robot.send_action({})
        assert time.perf_counter() - start >= 9 / 50  # never ahead of simulated time
    finally:
        robot.disconnect()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"camera": "top"}, "camera"),
        ({"gravity": "sideways"}, "gravity"),
        ({"max_relative_target": 0.0}, "max_relative_target"),
        ({"step_reference": "goal"}, "step_reference"),
        ({"control_hz": -1.0}, "control_hz"),
    ],
)
def test_bad_config_is_a_clear_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DexHandSimConfig(**kwargs)


def test_safe_command_step_then_limit():
    lower, upper = np.array([-10.0, -10.0]), np.array([100.0, 100.0])
    out = safe_command(np.array([50.0, -50.0]), np.array([95.0, 0.0]), lower, upper, 20.0)
    assert out.tolist() == [75.0, -10.0]
    # Present 30 degrees past the limits (after a collision): one step back toward them, not
    # a 30 degree jump to the limit (issue 10); within a step of them: inside them.
    out = safe_command(np.array([120.0, 0.0]), np.array([130.0, 0.0]), lower, upper, 5.0)
    assert out.tolist() == [125.0, 0.0]
    out = safe_command(np.array([-50.0, 0.0]), np.array([-30.0, 0.0]), lower, upper, 5.0)
    assert out.tolist() == [-25.0, 0.0]
    out = safe_command(np.array([120.0, 0.0]), np.array([103.0, 0.0]), lower, upper, 5.0)
    assert out.tolist() == [100.0, 0.0]


def test_cli_parses_robot_type():
    @dataclass
    class Wrapper:
        robot: RobotConfig

    args = ["--robot.type=dexhand_sim", "--robot.camera=side", "--robot.control_hz=15"]
    cfg = draccus.parse(Wrapper, args=args).robot
    assert isinstance(cfg, DexHandSimConfig)
    assert (cfg.camera, cfg.control_hz, cfg.max_relative_target) == ("side", 15.0, 20.0)
    assert cfg.step_reference == "present_position"  # the documented default
