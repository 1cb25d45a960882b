"""A hot or overloaded servo relaxes and is restored; the other joints hold, nothing raises."""

from __future__ import annotations

import time

import numpy as np
import pytest
from bus_fixtures import FAST_TIMEOUT_MS, positions, tick_deg

from dexhand.robots.bus.emulator_faults import FaultSpec
from dexhand.robots.bus.errors import ServoStatusError

HOT_ID, HOT_JOINT = 9, "ring_mcp_flex"
LIMIT_C, COOLING_C = 60.0, 5.0


def relaxing_robot(emulator_factory, robot_factory, protocol: str, **config):
    emu = emulator_factory(protocol, seed=4)
    robot = robot_factory(
        emu,
        relax=True,
        relax_temperature_c=LIMIT_C,
        relax_cooling_c=COOLING_C,
        timeout_margin_ms=FAST_TIMEOUT_MS,
        use_temperature=True,
        **config,
    )
    robot.connect()
    return emu, robot


# The RAM torque limit each protocol relaxes, and its value at the configured 60 %.
TORQUE_REGISTER = {"feetech-sts": ("Torque_Limit", 600), "dynamixel": ("Goal_PWM", 531)}


def test_a_servo_heating_in_a_grasp_is_relaxed_and_restored(emulator_factory, robot_factory):
    """The ring finger presses an object (blocked, its goal 30 deg on): it heats under load,
    crosses 60 C, drops to a 20 % torque limit, cools and gets its 60 % back."""
    emu, robot = relaxing_robot(emulator_factory, robot_factory, "feetech-sts")
    servo = emu.servos[HOT_ID]
    with emu._lock:
        servo.update()
        servo.stops = (servo.actual - 1, servo.actual + 1)  # the object
        servo.heat_c_per_s = 200.0  # at 60 %: 92 C at equilibrium, 52 C at 20 %
    goal = {f"{j}.pos": o for j, o in zip(robot.hand.joint_names, robot._goal_deg, strict=True)}
    k = robot.hand.joint_names.index(HOT_JOINT)
    marks, limits, temps = [], [], []
    deadline = time.monotonic() + 10.0  # about 1 s idle; ends once relaxed and restored
    while time.monotonic() < deadline and not (1.0 in marks and marks[-1] == 0.0):
        goal[f"{HOT_JOINT}.pos"] = robot._goal_deg[k] + 10.0  # keeps pressing (step limit 10)
        robot.send_action(goal)
        obs = robot.get_observation()
        marks.append(obs[f"{HOT_JOINT}.relaxed"])
        limits.append(emu.register(HOT_ID, "Torque_Limit"))
        temps.append(obs[f"{HOT_JOINT}.temp"])
        others = [obs[f"{j}.relaxed"] for j in robot.hand.joint_names if j != HOT_JOINT]
        assert others == [0.0] * 15
        time.sleep(0.01)
    first = marks.index(1.0)
    assert temps[first] >= LIMIT_C and max(temps[:first]) < LIMIT_C  # relaxed when it crossed
    assert limits[first] == 200 and 600 in limits[first + 1 :]  # 20 %, then 60 % again
    restored = first + marks[first:].index(0.0)
    assert temps[restored] <= LIMIT_C - COOLING_C
    assert {emu.register(i, "Torque_Limit") for i in emu.servos if i != HOT_ID} == {600}
    assert [what for joint, what, _ in robot.relaxer.log] == ["relaxed", "restored"]


@pytest.mark.parametrize("flag", ["overload", "overheat"])
def test_a_persistent_flag_relaxes_that_joint_until_it_clears(
    emulator_factory, robot_factory, protocol, flag
):
    emu, robot = relaxing_robot(emulator_factory, robot_factory, protocol)
    reg, full = TORQUE_REGISTER.get(protocol, ("", 0))
    emu.faults = [FaultSpec("error_bits", rate=1.0, motor=HOT_ID, bits=(flag,))]
    obs = robot.get_observation()  # no ServoStatusError: the joint relaxes
    assert obs[f"{HOT_JOINT}.relaxed"] == 1.0 and HOT_ID in robot.relaxer.relaxed
    if reg:
        assert emu.register(HOT_ID, reg) == round(full / 3)  # 20 % of 60 %'s; the others hold
    else:  # SCS: no RAM torque limit, so torque off
        assert emu.register(HOT_ID, "Torque_Enable") == 0
    assert emu.register(1, "Torque_Enable") == 1
    emu.faults = []
    obs = robot.get_observation()
    assert obs[f"{HOT_JOINT}.relaxed"] == 0.0 and not robot.relaxer.relaxed
    if reg:
        assert emu.register(HOT_ID, reg) == full
    assert emu.register(HOT_ID, "Torque_Enable") == 1
    truth = emu.joint_angles_deg()
    assert np.abs(positions(obs, robot) - truth).max() <= 1.01 * tick_deg(emu)


def test_other_flags_still_raise_with_relax_on(emulator_factory, robot_factory):
    emu, robot = relaxing_robot(emulator_factory, robot_factory, "feetech-sts")
    emu.faults = [FaultSpec("error_bits", rate=1.0, motor=HOT_ID, bits=("voltage",))]
    with pytest.raises(ServoStatusError, match=r"motor 9 \(ring_mcp_flex\) reports voltage"):
        robot.get_observation()


def test_the_relax_limit_is_checked_only_when_relax_is_on():
    from dexhand.robots.real.config_dexhand import DexHandConfig

    DexHandConfig(port="/dev/null", torque_limit_pct=15.0)  # relax off: 20 % unused
    with pytest.raises(ValueError, match="relax_torque_pct"):
        DexHandConfig(port="/dev/null", torque_limit_pct=15.0, relax=True)
