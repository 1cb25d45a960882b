"""Safety of the ``dexhand`` bus robot's ``send_action``, checked on the emulator's registers.

The reference is what each servo was told: its Goal_Position register, turned into a joint
angle from the servo's own mounting (encoder zero and drive direction), never the robot's
calibration code. The limits (the paper's Table III) are written in tests/joint_limits.py,
the step here (the documented ``max_relative_target`` default). The shared contract
(dexhand.robots.safety): a NaN/inf in any joint rejects the whole action and nothing is
written; joints missing from an action keep their previous goal; the bus robot counts the
step from its previous goal by default (``step_reference="previous_goal"``; ``dexhand_sim``
from the present position, see test_sim_robot.py).
"""

# ruff: noqa: F811  (the bus_fixtures fixtures are imported, then named as test arguments)

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from bus_fixtures import goal_deg_to_the_tick, tick_deg
from joint_limits import LOWER, UPPER

from dexhand.robots.bus.emulator import ServoEmulator
from dexhand.robots.real.dexhand_robot import DexHand, DexHandConfig

STEP_DEG = 10.0  # DexHandConfig.max_relative_target default, per send_action
EPS = 1e-9  # float noise only: a goal is never past a limit or the step, not even by rounding


def swept_robot(robot_factory, emu: ServoEmulator, directory: Path, **config) -> DexHand:
    """A robot whose calibrated ranges reach 3 degrees past the joint limits, as a sweep to the
    end stops records them: the servo range then does not clamp at the limits, only
    ``send_action`` does (with the emulator's exact calibration the range would hide it)."""
    margin = round(3.0 * emu.layout.ticks_per_deg)
    cal = emu.true_calibration()
    for c in cal.values():
        c["range_min"] = max(0, c["range_min"] - margin)
        c["range_max"] = min(emu.layout.resolution - 1, c["range_max"] + margin)
    path = directory / "swept.json"
    path.write_text(json.dumps(cal, indent=4))
    return robot_factory(emu, calibrated=False, id="swept", calibration_file=path, **config)


def _send(robot: DexHand, values: np.ndarray | dict[str, float]) -> np.ndarray:
    """send_action, then a read (the broadcast write has been handled once a read returns);
    the returned goals as an array."""
    names = robot.hand.joint_names
    if not isinstance(values, dict):
        values = {f"{n}.pos": float(v) for n, v in zip(names, values, strict=True)}
    sent = robot.send_action(values)
    robot.get_observation()
    return np.array([sent[f"{n}.pos"] for n in names])


def _within_a_tick_inward(goal, expected, prev, tick) -> None:
    """``goal`` is ``expected`` rounded toward ``prev`` by less than one tick (or exact)."""
    toward = np.sign(prev - expected)
    err = (goal - expected) * np.where(toward == 0, 1.0, toward)
    assert np.all(np.abs(goal - expected) <= tick + EPS), np.abs(goal - expected).max()
    assert np.all(err >= -EPS), err.min()  # never beyond the clamp it was rounded from


def test_goal_registers_are_clamped_to_limits_and_step(
    emulator_factory,
    robot_factory,
    protocol,
    tmp_path,
):
    """From 5 degrees inside one limit, far past it: the goal stops at that limit; then toward
    the other limit: exactly 10 degrees per call (one tick inward at most) until it is reached."""
    emu = emulator_factory(protocol)
    tick = tick_deg(emu)
    up = np.arange(16) % 2 == 0  # half the joints start near the upper limit, half the lower
    start = np.where(up, UPPER - 5, LOWER + 5)
    emu.set_joint_angles_deg(start)
    robot = swept_robot(robot_factory, emu, tmp_path)
    assert robot.config.max_relative_target == STEP_DEG
    robot.connect()
    prev = goal_deg_to_the_tick(emu)
    assert np.abs(prev - start).max() <= tick + EPS  # configure holds the present pose

    # Past the near limit: the step (10) would allow limit + 5; the limit wins.
    near = np.where(up, UPPER, LOWER)
    sent = _send(robot, np.where(up, UPPER + 30, LOWER - 30))
    goal = goal_deg_to_the_tick(emu)
    assert np.abs(sent - goal).max() <= EPS  # what send_action returns is what was written
    _within_a_tick_inward(goal, near, prev, tick)
    assert np.all(goal <= UPPER + EPS) and np.all(goal >= LOWER - EPS)

    # Toward the far limit, 180 degrees away at most: 18 calls of 10, then held there.
    far = np.where(up, LOWER, UPPER)
    prev = goal
    for _ in range(19):
        sent = _send(robot, np.where(up, LOWER - 30, UPPER + 30))
        goal = goal_deg_to_the_tick(emu)
        assert np.abs(sent - goal).max() <= EPS
        assert np.abs(goal - prev).max() <= STEP_DEG + EPS  # never more than one step
        expected = np.clip(np.clip(far, prev - STEP_DEG, prev + STEP_DEG), LOWER, UPPER)
        _within_a_tick_inward(goal, expected, prev, tick)
        assert np.all(goal <= UPPER + EPS) and np.all(goal >= LOWER - EPS)
        prev = goal
    _within_a_tick_inward(goal, far, near, tick)


def test_step_is_counted_from_the_previous_goal(emulator_factory, robot_factory, tmp_path):
    """The bus robot's step reference is its previous goal, not the present position: with the
    joints not moving (torque off), three calls toward a far target put the goal 30 degrees out."""
    emu = emulator_factory("feetech-sts")
    tick = tick_deg(emu)
    robot = swept_robot(robot_factory, emu, tmp_path)
    assert robot.config.step_reference == "previous_goal"  # the documented default
    robot.connect()
    robot.bus.disable_torque()
    start = emu.joint_angles_deg()
    prev = goal_deg_to_the_tick(emu)
    for _ in range(3):
        _send(robot, np.full(16, 60.0))
        goal = goal_deg_to_the_tick(emu)
        _within_a_tick_inward(goal, prev + STEP_DEG, prev, tick)  # 10 from the previous goal
        prev = goal
    assert np.all(goal - start >= 3 * (STEP_DEG - tick) - tick)  # 30 out, not 10
    assert np.abs(emu.joint_angles_deg() - start).max() <= EPS  # the hand never moved


def test_without_a_step_limit_only_the_joint_limits_clamp(
    emulator_factory,
    robot_factory,
    tmp_path,
):
    emu = emulator_factory("dynamixel")
    tick = tick_deg(emu)
    robot = swept_robot(robot_factory, emu, tmp_path, max_relative_target=None)
    robot.connect()
    prev = goal_deg_to_the_tick(emu)
    _send(robot, UPPER + 30)
    _within_a_tick_inward(goal_deg_to_the_tick(emu), UPPER, prev, tick)
    prev = goal_deg_to_the_tick(emu)
    _send(robot, LOWER - 30)
    _within_a_tick_inward(goal_deg_to_the_tick(emu), LOWER, prev, tick)


def test_step_from_the_present_position_when_asked(emulator_factory, robot_factory, tmp_path):
    """``step_reference="present_position"``: with the joints not moving (torque off), three
    calls toward a far target leave the goal 10 degrees from where the hand is, not 30."""
    emu = emulator_factory("feetech-sts")
    tick = tick_deg(emu)
    robot = swept_robot(robot_factory, emu, tmp_path, step_reference="present_position")
    robot.connect()
    robot.bus.disable_torque()
    start = emu.joint_angles_deg()
    for _ in range(3):
        _send(robot, np.full(16, 60.0))
        # 10 from the present position as read (within half a tick of the true one), rounded
        assert np.abs(goal_deg_to_the_tick(emu) - (start + STEP_DEG)).max() <= 1.5 * tick + EPS
    assert np.abs(emu.joint_angles_deg() - start).max() <= EPS  # the hand never moved


@pytest.mark.parametrize(
    "option, match",
    [
        ({"max_relative_target": 0.0}, "robot.max_relative_target"),
        ({"step_reference": "goal"}, "robot.step_reference"),
    ],
)
def test_bad_safety_options_are_a_clear_error(option, match):
    with pytest.raises(ValueError, match=match):
        DexHandConfig(port="/dev/null", **option)


def _goal_registers(emu: ServoEmulator) -> dict[int, int]:
    return {sid: emu.register(sid, "Goal_Position") for sid in emu.hand.servo_ids}


def _holding_goals_at_5_deg(
    emulator_factory, robot_factory, directory: Path
) -> tuple[ServoEmulator, DexHand, np.ndarray]:
    """A connected swept robot on a feetech-scs bus that was sent 5 degrees on every joint:
    the emulator, the robot and what ``send_action`` returned."""
    emu = emulator_factory("feetech-scs")
    robot = swept_robot(robot_factory, emu, directory)
    robot.connect()
    return emu, robot, _send(robot, np.full(16, 5.0))


def test_non_finite_action_is_rejected_whole_and_nothing_is_written(
    emulator_factory,
    robot_factory,
    tmp_path,
):
    """NaN/inf in one joint rejects the whole action: a ValueError naming that joint, no goal
    register written (not even the finite joints'), and the next action steps from the goals
    held before it."""
    emu, robot, first = _holding_goals_at_5_deg(emulator_factory, robot_factory, tmp_path)
    tick = tick_deg(emu)
    names = robot.hand.joint_names
    regs = _goal_registers(emu)
    for bad in (float("nan"), float("inf"), float("-inf")):
        action = {f"{n}.pos": 8.0 for n in names}
        action["middle_dip.pos"] = bad
        with pytest.raises(ValueError, match=r"non-finite.*\['middle_dip'\]"):
            robot.send_action(action)
        robot.get_observation()  # any write sent before this read has been handled
        assert _goal_registers(emu) == regs
        # Several bad joints: all named, still nothing written.
        action["index_pip.pos"] = bad
        with pytest.raises(ValueError, match=r"non-finite.*\['index_pip', 'middle_dip'\]"):
            robot.send_action(action)
        robot.get_observation()
        assert _goal_registers(emu) == regs
    # An action of nothing but NaN is rejected too.
    with pytest.raises(ValueError, match="non-finite"):
        robot.send_action({f"{n}.pos": float("nan") for n in names})
    robot.get_observation()
    assert _goal_registers(emu) == regs
    # The loop may go on: a finite action is applied from the goals held before the rejection.
    sent = _send(robot, np.full(16, 5.0 + 2 * STEP_DEG))
    _within_a_tick_inward(goal_deg_to_the_tick(emu), first + STEP_DEG, first, tick)
    assert np.abs(sent - goal_deg_to_the_tick(emu)).max() <= EPS


def test_missing_joints_keep_their_previous_goal(emulator_factory, robot_factory, tmp_path):
    """A joint missing from the action keeps its goal register; the others move."""
    emu, robot, first = _holding_goals_at_5_deg(emulator_factory, robot_factory, tmp_path)
    tick = tick_deg(emu)
    names = robot.hand.joint_names
    regs = _goal_registers(emu)
    missing = {"ring_mcp_abd", "thumb_ip"}
    sent = _send(robot, {f"{n}.pos": 8.0 for n in names if n not in missing})
    goal = goal_deg_to_the_tick(emu)
    held = np.array([n in missing for n in names])
    assert np.array_equal(sent[held], first[held])
    for sid, keep in zip(emu.hand.servo_ids, held, strict=True):
        if keep:
            assert emu.register(sid, "Goal_Position") == regs[sid]
    assert np.abs(goal[~held] - 8.0).max() <= tick + EPS
    assert np.abs(sent - goal).max() <= EPS
    # An empty action writes the same goals again.
    regs = _goal_registers(emu)
    _send(robot, {})
    assert _goal_registers(emu) == regs
