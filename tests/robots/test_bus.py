"""The checked bus against the emulator, below the robot: reads, writes and error types.

Bus-level reads under the four reply faults (drop, corrupt, truncate, late) are compared with
the emulator's Present_Position; a fault ends in a recovering retry or a named error, never in
a wrong value. Also: the reply framing, re-asking only the motors that failed, timeouts sized
from the wire time, per-motor error counters and late replies of a failed transaction. The
full fault matrix (every fault kind, reads and writes, every protocol) runs through the robot
in ``test_robot.py``.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from bus_fixtures import FAST_TIMEOUT_MS, random_pose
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
    options.setdefault("timeout_margin_ms", FAST_TIMEOUT_MS)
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


def test_read_write_match_the_servos(emulator_factory, protocol):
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
def test_reply_faults_never_return_a_wrong_value(emulator_factory, protocol, fault):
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
    assert bus.stats.timeouts + bus.stats.bad_replies >= 3  # the checks saw the faults
    assert ok >= 20, f"only {ok} of 25 reads recovered ({errors} errors)"


def test_late_reply_plain_lerobot_lies_checked_bus_does_not(emulator_factory):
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
    # resync 5 ms: the late reply (80 ms) comes after the read gave up, as with lerobot's bus
    bus = checked_bus(emu, timeout_margin_ms=50, resync_ms=5, retries=0)
    got, truth = scenario(lambda: bus.read("Present_Position", "index_pip", normalize=False))
    assert got == truth  # the late reply was flushed (the kernel may drop it uncounted)


def test_missing_motor_at_connect_lists_the_ids(emulator_factory, protocol):
    emu = emulator_factory(protocol, faults=[FaultSpec("missing", motor=6)])
    bus = make_bus(
        protocol,
        emu.port,
        motors_for(emu),
        BusOptions(timeout_margin_ms=FAST_TIMEOUT_MS, retries=2),
    )
    with pytest.raises(MissingMotorsError, match=r"missing motor IDs \[6\]") as info:
        bus.connect()
    assert info.value.missing == [6]
    assert "middle_mcp_abd" in str(info.value)


def test_status_error_bits_are_named(emulator_factory, protocol):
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


def test_persistent_drop_is_a_clear_error(emulator_factory, protocol):
    emu = emulator_factory(protocol)
    bus = checked_bus(emu, retries=2)
    emu.faults = [FaultSpec("drop", rate=1.0, motor=9)]
    with pytest.raises(NoReplyError, match=r"no reply from motor 9 \(ring_mcp_flex\).*3 attempts"):
        read_positions(bus, emu)


def test_disconnect_is_a_port_error(emulator_factory, protocol):
    """The cable pulled during a read: PortLostError naming the port, not a missing reply."""
    emu = emulator_factory(protocol)
    bus = checked_bus(emu)
    emu.faults = [FaultSpec("disconnect", rate=1.0)]
    with pytest.raises(BusError) as info:
        read_positions(bus, emu)
    assert type(info.value) is PortLostError, f"{type(info.value).__name__}: {info.value}"
    assert f"serial port '{emu.port}' failed" in str(info.value)


def test_every_call_after_a_lost_port_is_port_lost_error(emulator_factory):
    emu = emulator_factory("feetech-sts")
    bus = checked_bus(emu)
    emu.faults = [FaultSpec("disconnect", rate=1.0)]
    with pytest.raises(PortLostError):
        read_positions(bus, emu)
    with pytest.raises(PortLostError, match=f"serial port '{emu.port}' failed"):
        read_positions(bus, emu)


def test_two_protocols_in_one_process_do_not_corrupt_each_other(emulator_factory):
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


def test_late_reply_of_a_failed_read_never_answers_the_next_one(emulator_factory):
    """SPEC §5, the hard case: the late reply lands in the middle of a read of another register.

    A Present_Position read of motor 3 gives up before its reply (80 ms late) comes; the next
    read, of Goal_Position (also 2 bytes, from the same motor), is sent while that reply is
    still on its way and sees it first; its own reply follows 5 ms later. It must return the
    goal, not the stale position.
    """
    emu = emulator_factory("feetech-sts")
    bus = checked_bus(emu, timeout_margin_ms=50, resync_ms=5, retries=0)
    emu.set_joint_angles_deg(np.full(16, 30.0))  # torque off: Present moves, Goal stays
    goal, present = emu.register(3, "Goal_Position"), emu.present_ticks(3)
    assert abs(goal - present) > 100
    emu.faults = [FaultSpec("late", rate=1.0, delay_ms=80, motor=3)]
    with pytest.raises(NoReplyError, match=r"motor 3 \(index_pip\)"):
        bus.read("Present_Position", "index_pip", normalize=False)
    emu.faults = [FaultSpec("late", rate=1.0, delay_ms=5, motor=3)]
    assert bus.read("Goal_Position", "index_pip", normalize=False) == goal
    assert bus.stats.bad_replies >= 1  # the stale reply was seen as one too many


def test_a_servo_that_keeps_answering_late_is_waited_for(emulator_factory):
    """Replies 5 margins late: each late window is twice the last, so the third catches one.

    Margin 20 ms (late windows 10, 20, 40 ms): the first reply arrives at 100 ms, inside the
    third window (about 70-110 ms); with windows of a constant 10 ms the three attempts would
    all be over by about 90 ms.
    """
    emu = emulator_factory("feetech-sts")
    bus = checked_bus(emu, timeout_margin_ms=20, retries=2)
    emu.set_joint_angles_deg(np.full(16, 25.0))
    emu.faults = [FaultSpec("late", rate=1.0, delay_ms=100, motor=3)]
    assert bus.read("Present_Position", "index_pip", normalize=False) == emu.present_ticks(3)
    assert bus.stats.per_motor[3].timeouts >= 2


def _frame_stream(dynamixel: bool) -> tuple[bytes, list[tuple[int, int, bytes]]]:
    """Status packets with one corrupted, one cut in half and some junk among intact ones."""
    from dexhand.robots.bus.emulator_packets import status_packet

    intact = [(1, 0, b"\x10\x08"), (3, 0x20, b"\xff\xff"), (5, 0, b"\xfd\x00"), (9, 0, b"")]
    pkt = [status_packet(dynamixel, *f) for f in intact]
    broken = status_packet(dynamixel, 2, 0, b"\x34\x12")
    cut = status_packet(dynamixel, 4, 0, b"\x00\x01")
    stream = (
        b"\x00\x13\xfe"  # junk before the replies
        + pkt[0]
        + broken[:-1]
        + bytes([broken[-1] ^ 0x5A])  # corrupted checksum / CRC
        + pkt[1]
        + cut[: len(cut) // 2]  # truncated: its length field claims the next packet's bytes
        + pkt[2]
        + pkt[3]
    )
    return stream, intact


@pytest.mark.parametrize("dynamixel", [False, True], ids=["feetech", "dynamixel"])
def test_framing_keeps_every_intact_reply_and_invents_none(dynamixel):
    from dexhand.robots.bus.frames import CORRUPT, take_dynamixel_status, take_feetech_status

    take = take_dynamixel_status if dynamixel else take_feetech_status
    stream, intact = _frame_stream(dynamixel)
    buf = bytearray(stream)
    frames, corrupt = [], 0
    while (frame := take(buf)) is not None:
        if frame == CORRUPT:
            corrupt += 1
        else:
            frames.append(frame)
    assert frames == intact  # the packet after the cut one is not swallowed
    assert corrupt >= 2
    # Fed one byte at a time (as a slow line delivers it), the same frames come out.
    buf, frames = bytearray(), []
    for byte in stream:
        buf.append(byte)
        while (frame := take(buf)) is not None:
            if frame != CORRUPT:
                frames.append(frame)
    assert frames == intact


def test_a_cut_reply_completed_by_the_next_one_is_not_a_reply():
    """FF FF 04 04 | FF FF F5 04 passes Feetech's checksum (~(04+04+FF+FF+F5) = 04): it is the
    head of a reply cut after 4 bytes plus the head of the next reply, not motor 4's data."""
    from dexhand.robots.bus.emulator_packets import status_packet
    from dexhand.robots.bus.frames import CORRUPT, take_feetech_status

    cut = status_packet(False, 4, 0, b"\x10\x08")[:4]
    nxt = status_packet(False, 0xF5, 0, b"\x01\x02")
    buf = bytearray(cut + nxt)
    assert (~sum(buf[2:7])) & 0xFF == buf[7]  # the merge would pass the checksum
    frames = []
    while (frame := take_feetech_status(buf)) is not None:
        frames.append(frame)
    assert frames == [CORRUPT, (0xF5, 0, b"\x01\x02")]


def test_two_cut_replies_in_a_row_are_not_one_reply():
    """Motor 15's reply cut after 7 of 14 bytes, then motor 16's cut the same way: the 14
    bytes form one frame of motor 15 whose checksum is 16's seventh byte; for a data byte that
    makes it pass, nothing follows, and the frame holds 16's head (FF FF 10 0A). Not a reply."""
    from dexhand.robots.bus.emulator_packets import status_packet
    from dexhand.robots.bus.frames import CORRUPT, take_feetech_status

    cut15 = status_packet(False, 15, 0, bytes([0xF1, 0x0B, 0, 0, 0, 0, 0x78, 0x20]))[:7]
    head16 = status_packet(False, 16, 0, bytes([0xB5, 0, 0, 0, 0, 0, 0x79, 0x20]))[:6]
    merged = cut15 + head16
    checksum = (~sum(merged[2:])) & 0xFF  # 16's second data byte, chosen so the merge passes
    buf = bytearray(merged + bytes([checksum]))
    assert len(buf) == 4 + buf[3]  # the length byte claims exactly these 14 bytes
    frames = []
    while (frame := take_feetech_status(buf)) is not None:
        frames.append(frame)
    assert frames and all(f == CORRUPT for f in frames)


def test_a_failed_reply_is_asked_again_alone(emulator_factory, monkeypatch):
    """One bad reply of 16 costs a re-ask of that motor, not a new read of all 16."""
    from dexhand import lerobot_compat as compat

    emu = emulator_factory("feetech-sts", seed=4)
    bus = checked_bus(emu, timeout_margin_ms=300)  # a wait for the timeout would show
    requests: list[list[int]] = []
    setup = compat.setup_sync_reader
    monkeypatch.setattr(
        compat,
        "setup_sync_reader",
        lambda b, ids, addr, n: (requests.append(list(ids)), setup(b, ids, addr, n)),
    )
    for kind in ("drop", "corrupt", "truncate"):
        emu.set_joint_angles_deg(np.full(16, 10.0 * len(requests)))
        emu.faults = [FaultSpec(kind, rate=1.0, motor=9)]
        requests.clear()
        stop_after_first = emu._reply

        def reply_once(sid, params, extra_error=0, _orig=stop_after_first):
            _orig(sid, params, extra_error)
            if sid == 9:
                emu.faults = []  # motor 9's next reply is healthy

        monkeypatch.setattr(emu, "_reply", reply_once)
        t0 = time.monotonic()
        got = read_positions(bus, emu)
        # Motor 10 answering in 9's turn tells at once that 9's reply is lost or broken.
        assert time.monotonic() - t0 < 0.2, f"{kind}: waited for the timeout"
        assert got == {i: emu.present_ticks(i) for i in bus.ids}, kind
        assert requests == [list(range(1, 17)), [9]], f"{kind}: asked {requests}"
        monkeypatch.undo()
        monkeypatch.setattr(
            compat,
            "setup_sync_reader",
            lambda b, ids, addr, n: (requests.append(list(ids)), setup(b, ids, addr, n)),
        )


@pytest.mark.parametrize("baudrate", [1_000_000, 57_600])
def test_timeout_is_the_wire_time_plus_the_margin(emulator_factory, baudrate):
    """A reply is waited for during the wire time of the transaction plus the margin."""
    emu = emulator_factory("feetech-sts")
    margin_ms, resync_ms = 5.0, 1.0
    bus = make_bus(
        emu.protocol,
        emu.port,
        motors_for(emu),
        BusOptions(timeout_margin_ms=margin_ms, resync_ms=resync_ms, retries=0),
    )
    bus.port_handler.baudrate = baudrate
    bus.connect()
    emu.faults = [FaultSpec("drop", rate=1.0, motor=16)]  # the last reply never comes
    t0 = time.monotonic()
    with pytest.raises(NoReplyError, match=r"motor 16 \(thumb_ip\)"):
        read_positions(bus, emu)
    elapsed_ms = 1000 * (time.monotonic() - t0)
    # Sync read of 16 x 2 bytes: 8 + 16 bytes out, 16 replies of 6 + 2 bytes, 10 bits a byte.
    wire_ms = (8 + 16 + 16 * (6 + 2)) * 10 / baudrate * 1000
    assert elapsed_ms >= wire_ms + margin_ms
    assert elapsed_ms <= wire_ms + margin_ms + resync_ms + 30  # slack: a loaded host


def test_error_counters_per_motor(emulator_factory):
    emu = emulator_factory("feetech-sts")
    bus = checked_bus(emu, timeout_margin_ms=10, retries=2)
    cases = [
        (FaultSpec("drop", rate=1.0, motor=4), NoReplyError),
        (FaultSpec("corrupt", rate=1.0, motor=9), BadReplyError),
        (FaultSpec("error_bits", rate=1.0, motor=2, bits=("overload",)), ServoStatusError),
    ]
    for fault, error in cases:
        emu.faults = [fault]
        with pytest.raises(error):
            read_positions(bus, emu)
        emu.faults = []
        read_positions(bus, emu)  # after a failure the line is suspect until a clean read
    per_motor = bus.stats.per_motor
    assert per_motor[4].timeouts == 3 and per_motor[4].bad_replies == 0
    assert per_motor[9].bad_replies == 3 and per_motor[9].timeouts == 0
    assert per_motor[2].status_errors == 3
    assert set(per_motor) == {2, 4, 9}  # the healthy motors count nothing
    assert bus.stats.timeouts == 3 and bus.stats.bad_replies == 3


def test_transient_status_flag_is_checked_again(emulator_factory, protocol):
    """A flag on one reply is re-read; only a flag that persists raises (see the robot tests)."""
    emu = emulator_factory(protocol, seed=2)
    bus = checked_bus(emu)
    emu.faults = [FaultSpec("error_bits", rate=0.3, motor=2, bits=("overheat",))]
    for _ in range(10):
        assert read_positions(bus, emu) == {i: emu.present_ticks(i) for i in bus.ids}
    assert bus.stats.per_motor[2].status_errors >= 1


def test_status_error_at_connect_is_named_as_such(emulator_factory, protocol):
    """An overloaded servo answers its ping: it is reported as overloaded, not as missing."""
    emu = emulator_factory(protocol, faults=[FaultSpec("error_bits", motor=5, bits=("overload",))])
    bus = make_bus(
        protocol, emu.port, motors_for(emu), BusOptions(timeout_margin_ms=FAST_TIMEOUT_MS)
    )
    with pytest.raises(
        ServoStatusError, match=r"motor 5 \(middle_mcp_flex\) answers but reports overload"
    ) as info:
        bus.connect()
    assert "did not answer" not in str(info.value)
    assert info.value.motor_id == 5 and "overload" in info.value.flags
    assert not isinstance(info.value, MissingMotorsError)


def test_disconnect_releases_the_port_when_torque_off_fails(emulator_factory, caplog):
    """The first servo's replies are lost: every other one still goes limp, the port closes."""
    emu = emulator_factory("feetech-sts")
    bus = checked_bus(emu, retries=1)
    bus.enable_torque()
    emu.faults = [FaultSpec("missing", motor=1)]  # deaf and mute: its torque stays on
    bus.disconnect()
    assert not bus.is_connected
    assert emu.register(1, "Torque_Enable") == 1
    assert all(emu.register(i, "Torque_Enable") == 0 for i in range(2, 17))
    assert "torque off failed on index_mcp_flex" in caplog.text


def test_writes_wait_while_the_port_takes_no_bytes(emulator_factory):
    """Goal writes faster than the servos read them fill the OS buffer: wait, do not fail."""
    import threading

    emu = emulator_factory("feetech-sts")
    bus = checked_bus(emu)
    held = threading.Event()

    def stall() -> None:  # the emulator stops reading after its next chunk, for 0.3 s
        with emu._lock:
            held.set()
            time.sleep(0.3)

    threading.Thread(target=stall).start()
    held.wait()
    t0 = time.monotonic()
    for k in range(800):  # 800 x 56 bytes: twice what the pty holds (20 KB here)
        bus.write_goal_ticks({i: 1000 + k for i in bus.ids})
    assert time.monotonic() - t0 > 0.1  # the writes did have to wait
    read_positions(bus, emu)  # replies come after the writes were handled
    assert all(emu.register(i, "Goal_Position") == 1799 for i in bus.ids)


def test_one_late_reply_does_not_stop_the_polling_for_the_next_ones():
    """The transport polls for replies that usually come within the spin limit; one reply
    7 ms late (a late fault) must not push the usual wait past it (it did, for 20 replies),
    while replies that are all slow still do (a loaded host: polling would cost more)."""
    from dexhand.robots.bus.transport import SPIN_MAX_S, SerialLine

    line = SerialLine(handler=None, port="test")
    line._usual_wait = 0.05e-3
    line._note_wait(time.monotonic() - 0.007)
    assert line._usual_wait < SPIN_MAX_S
    for _ in range(40):
        line._note_wait(time.monotonic() - 0.002)
    assert line._usual_wait > SPIN_MAX_S


@pytest.mark.parametrize("fault", ["late", "corrupt", "error_bits"])
def test_scs_reads_in_step_skip_the_exchange_and_hand_it_the_irregular_ones(
    emulator_factory,
    monkeypatch,
    fault,
):
    """An SCS observation (16 one-motor reads) on a line in step takes each verified reply at
    once; a read that meets anything else (here motor 9's reply late, corrupted or with a
    status flag) is handed to the exchange with its bytes, which decides as it always did."""
    from dexhand.robots.bus import checked_bus as module

    exchanges: list[list[int]] = []

    class CountedExchange(module.Exchange):
        def __init__(self, bus, what, motor_ids, *args, **kwargs):
            exchanges.append(list(motor_ids))
            super().__init__(bus, what, motor_ids, *args, **kwargs)

    monkeypatch.setattr(module, "Exchange", CountedExchange)
    emu = emulator_factory("feetech-scs")
    bus = checked_bus(emu, timeout_margin_ms=20.0, on_servo_error="warn")
    emu.set_joint_angles_deg(np.full(16, 20.0))
    exchanges.clear()
    positions = bus.read_registers(["Present_Position"])["Present_Position"]
    assert positions == {i: emu.present_ticks(i) for i in bus.ids}
    assert exchanges == []
    delay = 30.0 if fault == "late" else 80.0  # late: past the 20 ms margin, before the re-ask
    emu.faults = [FaultSpec(fault, rate=1.0, delay_ms=delay, motor=9, bits=("overheat",))]
    if fault == "corrupt":  # every attempt corrupted: a named error, no value
        with pytest.raises(BadReplyError, match=r"motor 9 \("):
            bus.read_registers(["Present_Position"])
    else:
        positions = bus.read_registers(["Present_Position"])["Present_Position"]
        assert positions == {i: emu.present_ticks(i) for i in bus.ids}
    if fault == "error_bits":  # a verified reply with a flag: taken, and the flag is named
        assert bus.stats.servo_errors[9] == ["overheat"]
    else:
        assert bus.stats.per_motor[9].timeouts + bus.stats.per_motor[9].bad_replies >= 1
    # motor 9 through the exchange; after a late one, also the next read, which takes it
    assert exchanges[0] == [9]
    assert set(map(tuple, exchanges)) <= ({(9,), (10,)} if fault == "late" else {(9,)})
    emu.faults = []
    exchanges.clear()
    assert bus.read_registers(["Present_Position"])["Present_Position"] == {
        i: emu.present_ticks(i) for i in bus.ids
    }
    # in step again; after a read that failed, its first read drains the line first
    assert exchanges == ([[1]] if fault == "corrupt" else [])
