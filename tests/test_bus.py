"""The checked bus against the emulator, below the robot: reads, writes and error types.

Bus-level reads under the four reply faults (drop, corrupt, truncate, late) are compared with
the emulator's Present_Position; a fault ends in a recovering retry or a named error, never in
a wrong value. The full fault matrix (every fault kind, reads and writes, every protocol) runs
through the robot in ``test_robot.py``.
"""

from __future__ import annotations

import termios
import time

import numpy as np
import pytest
from bus_fixtures import FAST_TIMEOUT_MS, emulator_factory, protocol, random_pose  # noqa: F401
from lerobot.motors import Motor, MotorNormMode
from lerobot.motors.feetech import FeetechMotorsBus

from dexhand.robots.bus.checked_bus import BusOptions
from dexhand.robots.bus.emulator_faults import FaultSpec
from dexhand.robots.bus.errors import (
    BadReplyError,
    BusError,
    MissingMotorsError,
    NoReplyError,
    PortLostError,
    ServoStatusError,
)
from dexhand.robots.bus.factory import make_bus


def motors_for(emu) -> dict[str, Motor]:
    return {
        n: Motor(i, emu.model, MotorNormMode.DEGREES)
        for n, i in zip(emu.hand.joint_names, emu.hand.servo_ids, strict=True)
    }


def checked_bus(emu, **options):
    options.setdefault("packet_timeout_ms", FAST_TIMEOUT_MS)
    bus = make_bus(emu.protocol, emu.port, motors_for(emu), BusOptions(**options))
    bus.connect()
    return bus


def read_positions(bus, emu) -> dict[int, int]:
    """Present_Position of every servo: one sync read, or one read each on SCS."""
    addr, n = bus.model_ctrl_table[emu.model]["Present_Position"]
    if emu.protocol == "feetech-scs":
        blocks = {i: bus.read_block(i, addr, n) for i in bus.ids}
    else:
        blocks = bus.sync_read_block(bus.ids, addr, n)
    return {i: bus._from_bytes(b) for i, b in blocks.items()}


def test_read_write_match_the_servos(emulator_factory, protocol):  # noqa: F811
    emu = emulator_factory(protocol)
    bus = checked_bus(emu)
    rng = np.random.default_rng(1)
    emu.set_joint_angles_deg(random_pose(emu.hand, rng))
    got = read_positions(bus, emu)
    assert got == {i: emu.present_ticks(i) for i in bus.ids}
    # A single read through lerobot's own API goes through the checked path too.
    assert bus.read("Present_Position", "index_pip", normalize=False) == emu.present_ticks(3)
    bus.write("Max_Torque_Limit" if protocol != "dynamixel" else "PWM_Limit", "ring_dip", 321)
    reg = "Max_Torque_Limit" if protocol != "dynamixel" else "PWM_Limit"
    assert emu.register(12, reg) == 321
    goal = {n: 1000 + 10 * k for k, n in enumerate(bus.motors)}
    bus.sync_write("Goal_Position", goal, normalize=False)
    read_positions(bus, emu)  # a broadcast has no reply: a read makes sure it was handled
    assert [emu.register(i, "Goal_Position") for i in bus.ids] == list(goal.values())
    assert bus.stats.failures == 0


FAULTS = [
    FaultSpec("drop", rate=0.03),
    FaultSpec("corrupt", rate=0.03),
    FaultSpec("truncate", rate=0.03),
    FaultSpec("late", rate=0.03, delay_ms=1.5 * FAST_TIMEOUT_MS),
]


@pytest.mark.parametrize("fault", FAULTS, ids=[f.kind for f in FAULTS])
def test_reply_faults_never_return_a_wrong_value(emulator_factory, protocol, fault):  # noqa: F811
    emu = emulator_factory(protocol, seed=7)
    bus = checked_bus(emu)
    emu.faults = [fault]  # after connect, so the handshake itself is clean
    rng = np.random.default_rng(3)
    ok = errors = 0
    for _ in range(25):
        emu.set_joint_angles_deg(random_pose(emu.hand, rng))  # torque is off: it stays put
        try:
            got = read_positions(bus, emu)
        except (NoReplyError, BadReplyError) as err:
            assert "motor" in str(err) and "attempts" in str(err)
            errors += 1
            continue
        truth = {i: emu.present_ticks(i) for i in bus.ids}
        assert got == truth, f"{fault.kind}: returned {got} while the servos hold {truth}"
        ok += 1
    assert emu.stats.faults.get(fault.kind, 0) >= 3, "the fault was not exercised"
    assert bus.stats.retries >= 1
    assert ok >= 20, f"only {ok} of 25 reads recovered ({errors} errors)"


def test_late_reply_plain_lerobot_lies_checked_bus_does_not(emulator_factory):  # noqa: F811
    """SPEC §5: a reply later than the timeout becomes the next request's answer."""
    emu = emulator_factory("feetech-sts")
    late = FaultSpec("late", rate=1.0, delay_ms=80, motor=3)
    plain = FeetechMotorsBus(emu.port, motors_for(emu))
    plain.connect()

    def scenario(read):
        emu.faults = [late]
        with pytest.raises(ConnectionError):
            read()
        emu.faults = []
        emu.set_joint_angles_deg(np.full(16, 40.0))  # the hand moves before the next read
        return read(), emu.present_ticks(3)

    got, truth = scenario(lambda: plain.read("Present_Position", "index_pip", normalize=False))
    assert got != truth  # lerobot's bus returned the stale, pre-move position
    plain.disconnect(disable_torque=False)
    time.sleep(0.1)

    emu.set_joint_angles_deg(np.zeros(16))
    bus = checked_bus(emu, packet_timeout_ms=50, retries=0)
    got, truth = scenario(lambda: bus.read("Present_Position", "index_pip", normalize=False))
    assert got == truth
    assert bus.stats.stale_bytes > 0  # the late reply was seen and thrown away


def test_missing_motor_at_connect_lists_the_ids(emulator_factory, protocol):  # noqa: F811
    emu = emulator_factory(protocol, faults=[FaultSpec("missing", motor=6)])
    bus = make_bus(
        protocol,
        emu.port,
        motors_for(emu),
        BusOptions(packet_timeout_ms=FAST_TIMEOUT_MS, retries=2),
    )
    with pytest.raises(MissingMotorsError, match=r"missing motor IDs \[6\]") as info:
        bus.connect()
    assert info.value.missing == [6]
    assert "middle_mcp_abd" in str(info.value)


def test_status_error_bits_are_named(emulator_factory, protocol):  # noqa: F811
    emu = emulator_factory(protocol)
    bus = checked_bus(emu)
    emu.faults = [FaultSpec("error_bits", motor=2, bits=("overheat", "overload"))]
    with pytest.raises(ServoStatusError, match=r"motor 2 \(index_mcp_abd\) reports") as info:
        read_positions(bus, emu)
    assert {"overheat", "overload"} <= set(info.value.flags)
    # With on_servo_error=warn the (valid) data comes back and the flags are kept.
    bus.options.on_servo_error = "warn"
    got = read_positions(bus, emu)
    assert got == {i: emu.present_ticks(i) for i in bus.ids}
    assert {"overheat", "overload"} <= set(bus.stats.servo_errors[2])


def test_persistent_drop_is_a_clear_error(emulator_factory, protocol):  # noqa: F811
    emu = emulator_factory(protocol)
    bus = checked_bus(emu, retries=2)
    emu.faults = [FaultSpec("drop", rate=1.0, motor=9)]
    with pytest.raises(NoReplyError, match=r"no reply from motor 9 \(ring_mcp_flex\).*3 attempts"):
        read_positions(bus, emu)


def test_disconnect_is_a_port_error(emulator_factory, protocol):  # noqa: F811
    """The cable pulled during a read: PortLostError naming the port, not a missing reply."""
    emu = emulator_factory(protocol)
    bus = checked_bus(emu)
    emu.faults = [FaultSpec("disconnect", rate=1.0)]
    with pytest.raises(BusError) as info:
        read_positions(bus, emu)
    assert type(info.value) is PortLostError, f"{type(info.value).__name__}: {info.value}"
    assert f"serial port '{emu.port}' failed" in str(info.value)


@pytest.mark.xfail(
    strict=True,
    raises=termios.error,
    reason="issue 10: the call after a lost port raises a raw termios.error, not PortLostError",
)
def test_every_call_after_a_lost_port_is_port_lost_error(emulator_factory):  # noqa: F811
    emu = emulator_factory("feetech-sts")
    bus = checked_bus(emu)
    emu.faults = [FaultSpec("disconnect", rate=1.0)]
    with pytest.raises(PortLostError):
        read_positions(bus, emu)
    with pytest.raises(PortLostError, match=f"serial port '{emu.port}' failed"):
        read_positions(bus, emu)


def test_two_protocols_in_one_process_do_not_corrupt_each_other(emulator_factory):  # noqa: F811
    """scservo_sdk keeps the byte order in a module global set by the last PacketHandler."""
    sts = emulator_factory("feetech-sts")
    bus_sts = checked_bus(sts)
    scs = emulator_factory("feetech-scs")
    bus_scs = checked_bus(scs)  # sets the SDK's global byte order to big-endian
    sts.set_joint_angles_deg(np.full(16, 20.0))
    assert read_positions(bus_sts, sts) == {i: sts.present_ticks(i) for i in bus_sts.ids}
    assert read_positions(bus_scs, scs) == {i: scs.present_ticks(i) for i in bus_scs.ids}
    bus_sts.write("Max_Torque_Limit", "index_dip", 700)
    assert sts.register(4, "Max_Torque_Limit") == 700
