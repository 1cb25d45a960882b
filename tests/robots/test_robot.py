"""The ``dexhand`` robot on the emulator: features, calibration, reading, writing."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from bus_fixtures import (
    positions,
    random_pose,
    tick_deg,
    write_true_calibration,
)

from dexhand.robots.real.calibration import CalibrationError
from dexhand.robots.real.dexhand_robot import DexHand, DexHandConfig


def test_features_are_readable_before_connect(hand_config):
    robot = DexHand(DexHandConfig(port="/dev/null", use_velocity=True, use_temperature=True))
    names = hand_config.joint_names
    assert list(robot.action_features) == [f"{n}.pos" for n in names]
    obs = robot.observation_features
    assert len(obs) == 3 * 16 and f"{names[0]}.vel" in obs and f"{names[-1]}.temp" in obs
    assert robot.cameras == {} and not robot.is_connected


def test_bad_config_values_are_named():
    with pytest.raises(ValueError, match="robot.protocol"):
        DexHandConfig(port="x", protocol="can")
    with pytest.raises(ValueError, match="robot.disconnect_behavior"):
        DexHandConfig(port="x", disconnect_behavior="explode")


def test_connect_read_write_per_protocol(emulator_factory, robot_factory, protocol):
    emu = emulator_factory(protocol)
    robot = robot_factory(emu, use_velocity=True, use_load=True, use_temperature=True)
    robot.connect()
    tol = 1.01 * tick_deg(emu)
    truth = emu.joint_angles_deg()
    obs = robot.get_observation()
    assert np.abs(positions(obs, robot) - truth).max() <= tol
    assert obs["index_pip.temp"] == pytest.approx(32.0, abs=5)
    # Configure wrote the torque limit (60 % by default).
    if protocol == "dynamixel":
        assert emu.register(1, "PWM_Limit") == round(885 * 0.6)
    else:
        assert emu.register(1, "Max_Torque_Limit") == 600
    assert all(emu.register(i, "Torque_Enable") == 1 for i in range(1, 17))

    target = random_pose(robot.hand, np.random.default_rng(0)) * 0.1  # within one 10 deg step
    sent = robot.send_action(
        {f"{j}.pos": v for j, v in zip(robot.hand.joint_names, target, strict=True)}
    )
    robot.get_observation()  # the broadcast write has been handled once a read returns
    for j in robot.joints:  # what send_action returns is exactly what the servo was given
        assert sent[f"{j.name}.pos"] == j.to_deg(emu.register(j.id, "Goal_Position"))
    sent_arr = np.array(list(sent.values()))
    assert np.abs(sent_arr - target).max() <= tol
    deadline = time.monotonic() + 5.0  # first-order servos settle on the goal (in real time)
    while time.monotonic() < deadline:
        if np.abs(emu.joint_angles_deg() - sent_arr).max() <= tol:
            break
        robot.get_observation()
    assert np.abs(positions(robot.get_observation(), robot) - sent_arr).max() <= 2 * tol


def test_clamping_step_limit_and_non_finite(emulator_factory, robot_factory):
    emu = emulator_factory("feetech-sts")
    robot = robot_factory(emu, max_relative_target=5.0)
    robot.connect()
    names = robot.hand.joint_names
    lower, upper = np.degrees(robot.hand.lower), np.degrees(robot.hand.upper)
    start = robot._goal_deg.copy()
    sent = robot.send_action({f"{n}.pos": 1000.0 for n in names})
    step = np.array(list(sent.values())) - start
    assert np.all(step <= 5.0 + 1e-9) and np.all(step >= 5.0 - tick_deg(emu))
    for _ in range(40):  # far beyond the limits: ends exactly inside them
        sent = robot.send_action({f"{n}.pos": 1000.0 for n in names})
    arr = np.array(list(sent.values()))
    assert np.all(arr <= upper) and np.all(arr >= upper - tick_deg(emu))
    for _ in range(60):
        sent = robot.send_action({f"{n}.pos": -1000.0 for n in names})
    arr = np.array(list(sent.values()))
    assert np.all(arr >= lower) and np.all(arr <= lower + tick_deg(emu))

    robot.get_observation()
    before = {j.id: emu.register(j.id, "Goal_Position") for j in robot.joints}
    with pytest.raises(ValueError, match=r"non-finite.*index_pip.*middle_dip"):
        robot.send_action({"index_pip.pos": float("nan"), "middle_dip.pos": float("inf")})
    robot.get_observation()  # NaN/inf rejects the whole action: nothing is written
    assert {j.id: emu.register(j.id, "Goal_Position") for j in robot.joints} == before
    with pytest.raises(ValueError, match="unknown action keys"):
        robot.send_action({"index_pip": 3.0})
    with pytest.raises(ValueError, match="index_pip.pos.*not a number"):
        robot.send_action({"index_pip.pos": "ten"})


@pytest.mark.parametrize("behavior,torque", [("hold", 1), ("torque_off", 0)])
def test_disconnect_behavior(emulator_factory, robot_factory, behavior, torque):
    emu = emulator_factory("dynamixel")
    robot = robot_factory(emu, disconnect_behavior=behavior)
    robot.connect()
    robot.disconnect()
    assert [emu.register(i, "Torque_Enable") for i in (1, 16)] == [torque, torque]


def _scripted_calibration(robot, emu):
    """Play the person at the terminal: homing pose, positive pose, sweep to both stops."""
    lower, upper = np.degrees(robot.hand.lower), np.degrees(robot.hand.upper)
    prompts = iter([lambda: emu.set_joint_angles_deg(0.0), lambda: emu.set_joint_angles_deg(15.0)])
    robot.prompt = lambda _msg: next(prompts)() or ""
    sweep = iter([lower - 10, upper + 10, np.zeros(16)])

    def sweep_done() -> bool:
        pose = next(sweep, None)
        if pose is None:
            return True
        emu.set_joint_angles_deg(pose)
        return False

    robot.sweep_done = sweep_done


def test_scripted_calibration_recovers_the_mounting(
    emulator_factory,
    robot_factory,
    protocol,
    tmp_path,
):
    emu = emulator_factory(protocol, seed=5)
    robot = robot_factory(emu, calibrated=False, id="fresh")
    robot.connect(calibrate=False)  # what lerobot-calibrate does first
    assert not robot.calibration
    _scripted_calibration(robot, emu)
    robot.calibrate()
    truth = emu.true_calibration()
    saved = json.loads((tmp_path / "fresh.json").read_text())
    for name, c in saved.items():
        assert c["drive_mode"] == truth[name]["drive_mode"], name
        assert abs(c["homing_offset"] - truth[name]["homing_offset"]) <= 1, name
    robot.configure()
    robot.bus.disable_torque()  # so the joints stay where the "hand" puts them
    emu.set_joint_angles_deg(random_pose(robot.hand, np.random.default_rng(2)))
    obs = robot.get_observation()
    assert np.abs(positions(obs, robot) - emu.joint_angles_deg()).max() <= 3 * tick_deg(emu)


def test_missing_calibration_without_terminal_is_a_clear_error(emulator_factory, robot_factory):
    emu = emulator_factory("feetech-sts")
    robot = robot_factory(emu, calibrated=False, id="nobody")
    with pytest.raises(CalibrationError, match="no calibration for robot id 'nobody'"):
        robot.connect()
    assert not robot.bus.is_connected


def test_corrupt_and_mismatched_calibration_files(emulator_factory, tmp_path):
    emu = emulator_factory("feetech-sts")

    def make(**kw):
        return DexHand(DexHandConfig(port=emu.port, calibration_dir=tmp_path, **kw))

    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(CalibrationError, match="broken.json is corrupt"):
        make(id="broken")
    with pytest.raises(CalibrationError, match="not found"):
        make(id="x", calibration_file=tmp_path / "nowhere.json")

    good = emu.true_calibration()
    cases = {
        "renamed": ({k.replace("ring", "pinky"): v for k, v in good.items()}, "missing"),
        "wrong_id": ({**good, "index_pip": {**good["index_pip"], "id": 9}}, "servo ID 9"),
        "short_range": (
            {
                **good,
                "thumb_ip": {**good["thumb_ip"], "range_max": good["thumb_ip"]["range_min"] + 50},
            },
            "does not cover the joint limits",
        ),
        "fields": ({**good, "index_dip": {"id": 4}}, "must have fields"),
    }
    for name, (data, message) in cases.items():
        (tmp_path / f"{name}.json").write_text(json.dumps(data))
        with pytest.raises(CalibrationError, match=message):
            make(id=name)
    # A protocol mismatch (an STS calibration on SCS servos) is caught by the range check.
    with pytest.raises(CalibrationError, match="range"):
        write_true_calibration(emu, tmp_path, "sts")
        make(id="sts", protocol="feetech-scs")


def test_calibration_file_applies_without_interaction(emulator_factory, robot_factory, tmp_path):
    emu = emulator_factory("feetech-sts")
    path = write_true_calibration(emu, tmp_path, "given")
    robot = robot_factory(emu, calibrated=False, id="other", calibration_file=path)
    robot.connect()  # no prompt: the file is written to the servos
    truth = emu.true_calibration()
    assert emu.register(5, "Homing_Offset") == truth["middle_mcp_flex"]["homing_offset"]
    assert robot.is_calibrated
    robot.calibrate()  # lerobot-calibrate with a file: apply and save under the robot id
    assert json.loads((tmp_path / "other.json").read_text()) == truth


def test_plugin_builds_the_robot_from_its_config(emulator_factory, tmp_path):
    from lerobot.robots import RobotConfig
    from lerobot.robots.utils import make_robot_from_config

    import lerobot_robot_dexhand  # noqa: F401  (what lerobot's plugin discovery imports)

    cfg_cls = RobotConfig.get_choice_class("dexhand")
    robot = make_robot_from_config(cfg_cls(port="/dev/null", calibration_dir=tmp_path))
    assert isinstance(robot, DexHand)


# -- calibration tolerance at its boundary --------------------------------------------------------

CAL_TOLERANCE_DEG = 5.0  # how far a calibrated range may fall short of a joint limit
STS_RESOLUTION = 4096  # STS3215: one turn
STS_CENTER = (STS_RESOLUTION - 1) // 2  # homing puts joint angle 0 at half a turn


def _sts_calibration(hand, joint: str, end: str, drive_mode: int, short_by: float) -> dict:
    """An STS calibration covering every limit by 2 deg, except ``joint`` at ``end``.

    There the range ends ``short_by`` deg inside the limit, rounded to a tick on the side
    that keeps ``short_by`` on its side of the tolerance (ticks are 0.088 deg apart).
    """
    tpd = STS_RESOLUTION / 360.0
    lower, upper = np.degrees(hand.lower), np.degrees(hand.upper)
    out = {}
    for k, (name, sid) in enumerate(zip(hand.joint_names, hand.servo_ids, strict=True)):
        sign = -1 if (name == joint and drive_mode) else 1
        lo_deg, hi_deg = lower[k] - 2.0, upper[k] + 2.0
        ticks = {
            "lower": STS_CENTER + sign * lo_deg * tpd,
            "upper": STS_CENTER + sign * hi_deg * tpd,
        }
        ticks = {e: round(t) for e, t in ticks.items()}
        if name == joint:
            limit = lower[k] if end == "lower" else upper[k]
            inward = 1 if end == "lower" else -1
            exact = STS_CENTER + sign * (limit + inward * short_by) * tpd

            def shortfall(
                tick: int, limit: float = limit, inward: int = inward, sign: int = sign
            ) -> float:
                return inward * (sign * (tick - STS_CENTER) / tpd - limit)

            below = short_by < CAL_TOLERANCE_DEG
            candidates = [math.floor(exact), math.ceil(exact)]
            ticks[end] = next(
                t
                for t in candidates
                if (shortfall(t) <= short_by if below else shortfall(t) >= short_by)
            )
            assert abs(shortfall(ticks[end]) - short_by) < 1.0 / tpd
        lo, hi = sorted(ticks.values())
        out[name] = {
            "id": sid,
            "drive_mode": int(sign < 0),
            "homing_offset": 0,
            "range_min": lo,
            "range_max": hi,
        }
    return out


@pytest.mark.parametrize("drive_mode", [0, 1])
@pytest.mark.parametrize("end", ["lower", "upper"])
@pytest.mark.parametrize("short_by", [CAL_TOLERANCE_DEG - 0.1, CAL_TOLERANCE_DEG + 0.1])
def test_calibration_tolerance_boundary(hand_config, tmp_path, short_by, end, drive_mode):
    """4.9 deg short of a joint limit is accepted, 5.1 deg is rejected naming the joint."""
    joint = "middle_pip"
    cal = _sts_calibration(hand_config, joint, end, drive_mode, short_by)
    (tmp_path / "tol.json").write_text(json.dumps(cal))
    cfg = DexHandConfig(
        port="/dev/null", protocol="feetech-sts", id="tol", calibration_dir=tmp_path
    )
    if short_by < CAL_TOLERANCE_DEG:
        robot = DexHand(cfg)
        got = robot.calibration[joint]
        assert (got.range_min, got.range_max) == (cal[joint]["range_min"], cal[joint]["range_max"])
    else:
        with pytest.raises(
            CalibrationError, match=rf"joint '{joint}': calibrated range .* does not cover"
        ):
            DexHand(cfg)
