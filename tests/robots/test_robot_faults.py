"""The ``dexhand`` robot under bus faults: the fault matrix, persistent faults, a lost port.

Every reply fault the emulator injects (drop, corrupt, truncate, late, error_bits) at 5 % and
20 % of replies, for every protocol, from connect on: no wrong value ever, connect succeeds,
and the share of observations that succeed and (5 %) the loop rate hold. Then one servo always
faulty, a servo missing, the cable pulled and the emulator process killed mid-loop.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest
from bus_fixtures import FAST_TIMEOUT_MS, positions, random_pose, tick_deg, true_goal_deg, wait_for

from dexhand.robots.bus.checked_bus import MotorErrors
from dexhand.robots.bus.emulator_faults import FAULT_KINDS, FaultSpec
from dexhand.robots.bus.errors import (
    BadReplyError,
    MissingMotorsError,
    NoReplyError,
    PortLostError,
    ServoStatusError,
)
from dexhand.robots.real.dexhand_robot import DexHand, DexHandConfig
from dexhand.robots.real.servo_settings import extra_register

# -- the fault matrix, through the robot ----------------------------------------------------------

MATRIX_MARGIN_MS = 5.0  # timeout margin of the matrix robots (a low-latency adapter's)
REPLY_FAULTS = ("drop", "corrupt", "truncate", "late", "error_bits")
# share of replies affected -> (observations made, share that must succeed)
MATRIX_RATES = {0.05: (100, 0.99), 0.20: (40, 0.95)}
# 5 %: the robot loop (observe + act) must keep this rate. The suite runs beside other jobs
# on 2 cores, so this is a floor that holds under load; idle (benchmarks/bench_bus.py, the
# same faults and margin, positions only) STS and Dynamixel keep 130-700 Hz, SCS 100-380 Hz
# (no sync read: a lost reply costs its timeout, 5.2 ms here, its re-ask after the other
# motors; a cut one its timeout only; a late one its delay, 7.2 ms).
LOADED_MIN_HZ = 20.0
MISSING_ID, MISSING_LABEL = 6, r"motor 6 \(middle_mcp_abd\)"
EXTRAS = {"use_velocity": True, "use_load": True, "use_temperature": True}


def limp_robot(emulator_factory, robot_factory, protocol: str, **config):
    """A connected robot with torque off, so the joints stay where the test puts them."""
    emu = emulator_factory(protocol, seed=11)
    config.setdefault("timeout_margin_ms", FAST_TIMEOUT_MS)
    robot = robot_factory(emu, **config)
    robot.connect()
    robot.bus.disable_torque()
    return emu, robot


def late_delay_ms(robot) -> float:
    """A delay 2 ms beyond the timeout of the robot's observation read: a late reply."""
    bus = robot.bus
    regs = ["Present_Position"] + [extra_register(robot.family, s) for s in robot._extras]
    spans = [bus._register_span(r) for r in regs]
    block = max(a + n for a, n in spans) - min(a for a, _ in spans)
    if bus.has_sync_read:
        n_out = (14 if robot.family == "dynamixel" else 8) + len(bus.ids)
        n_back = len(bus.ids) * (bus._status_overhead + block)
    else:
        n_out, n_back = 8, bus._status_overhead + block
    return bus.line.wire_ms(n_out + n_back) + bus.options.timeout_margin_ms + 2.0


def assert_goals_landed(emu, robot, sent: dict[str, float], absent: tuple[int, ...] = ()) -> None:
    """Each present servo's Goal_Position is exactly the tick behind what send_action returned."""

    def exact() -> bool:
        return all(
            j.to_deg(emu.register(j.id, "Goal_Position")) == sent[f"{j.name}.pos"]
            for j in robot.joints
            if j.id not in absent
        )

    assert wait_for(exact), "the servos' goals are not what send_action returned"
    present = [k for k, sid in enumerate(robot.hand.servo_ids) if sid not in absent]
    sent_arr = np.array([sent[f"{n}.pos"] for n in robot.hand.joint_names])
    err = np.abs(true_goal_deg(emu) - sent_arr)[present]
    assert err.max() <= 1.01 * tick_deg(emu), "goal angle differs from the emulator's mounting"


def assert_observation_is_true(emu, robot, obs: dict) -> None:
    """Every value is the servo's state now: positions within one tick, the rest exactly."""
    truth = emu.joint_angles_deg()
    got = positions(obs, robot)
    assert np.abs(got - truth).max() <= 1.01 * tick_deg(emu), f"read {got}, servos hold {truth}"
    for j in robot.joints:
        assert obs[f"{j.name}.temp"] == emu.register(j.id, "Present_Temperature"), j.name
        assert emu.register(j.id, "Present_Velocity") == 0 and obs[f"{j.name}.vel"] == 0.0, j.name
        load_reg = "Present_Current" if emu.protocol == "dynamixel" else "Present_Load"
        assert emu.register(j.id, load_reg) == 0 and obs[f"{j.name}.load"] == 0.0, j.name


def test_fault_matrix_covers_every_fault_the_emulator_injects():
    # "reopen" (a port that resets and comes back): tests/robots/test_reconnect.py
    assert set(REPLY_FAULTS) | {"missing", "disconnect", "reopen"} == set(FAULT_KINDS)


@pytest.mark.parametrize("rate", list(MATRIX_RATES))
@pytest.mark.parametrize("kind", REPLY_FAULTS)
def test_fault_matrix_through_the_robot(emulator_factory, robot_factory, protocol, kind, rate):
    """Under each reply fault, from connect on: never a wrong value, and the hand stays usable.

    Connect must succeed; every observation either returns the servos' true state or raises
    one of the project's bus errors naming a motor, and at most 1 % (5 % of replies
    affected) or 5 % (20 %) of them may raise. A broadcast goal write has no reply, so it
    must land exactly on every servo.
    """
    n_obs, min_share = MATRIX_RATES[rate]
    emu = emulator_factory(protocol, seed=11)
    robot = robot_factory(emu, timeout_margin_ms=MATRIX_MARGIN_MS, **EXTRAS)
    emu.faults = [FaultSpec(kind, rate=rate, delay_ms=late_delay_ms(robot), bits=("overheat",))]
    robot.connect()
    robot.bus.disable_torque()  # limp: the joints stay where the test puts them
    rng = np.random.default_rng(5)
    names = robot.hand.joint_names
    ok, busy_s = 0, 0.0
    for _ in range(n_obs):
        emu.set_joint_angles_deg(random_pose(robot.hand, rng))
        action = {f"{n}.pos": v for n, v in zip(names, random_pose(robot.hand, rng), strict=True)}
        t0 = time.perf_counter()
        sent = robot.send_action(action)
        busy_s += time.perf_counter() - t0
        assert_goals_landed(emu, robot, sent)
        t0 = time.perf_counter()
        try:
            obs = robot.get_observation()
        except (NoReplyError, BadReplyError, ServoStatusError) as err:
            assert re.search(r"motor \d+ \(", str(err)), err
            continue
        finally:
            busy_s += time.perf_counter() - t0
        assert_observation_is_true(emu, robot, obs)
        ok += 1
    assert emu.stats.faults.get(kind, 0) >= 10, "the fault was not exercised"
    stats = robot.bus.stats
    caught = sum(m.timeouts + m.bad_replies + m.status_errors for m in stats.per_motor.values())
    assert caught >= 10, "the checks did not see the faults"
    if kind == "late":  # the delay is beyond the timeout: the replies did come late
        assert sum(m.timeouts for m in stats.per_motor.values()) >= 5
    assert ok >= min_share * n_obs, f"{kind} {rate:.0%}: {ok} of {n_obs} observations"
    if rate == 0.05:
        hz = n_obs / busy_s
        assert hz >= LOADED_MIN_HZ, f"{kind} {rate:.0%}: robot loop at {hz:.0f} Hz"


def test_missing_servo_is_named_at_connect_and_at_every_read(
    emulator_factory,
    robot_factory,
    protocol,
):
    emu = emulator_factory(protocol, seed=11, faults=[FaultSpec("missing", motor=MISSING_ID)])
    robot = robot_factory(emu, timeout_margin_ms=MATRIX_MARGIN_MS, retries=2)
    with pytest.raises(MissingMotorsError, match=rf"missing motor IDs \[6\]: {MISSING_LABEL}"):
        robot.connect()
    assert not robot.bus.is_connected
    emu.faults = []
    robot.connect()
    robot.bus.disable_torque()
    emu.faults = [FaultSpec("missing", motor=MISSING_ID)]  # the servo drops off the bus
    names = robot.hand.joint_names
    for _ in range(3):
        sent = robot.send_action({f"{n}.pos": 1.0 for n in names})
        assert_goals_landed(emu, robot, sent, absent=(MISSING_ID,))
        with pytest.raises(NoReplyError, match=MISSING_LABEL):
            robot.get_observation()


PERSISTENT = {  # one servo always faulty -> the error that names it
    "drop": (NoReplyError,),
    "corrupt": (BadReplyError,),
    "truncate": (NoReplyError, BadReplyError),
    "error_bits": (ServoStatusError,),
}


def test_persistent_fault_names_the_servo_then_reads_recover(
    emulator_factory,
    robot_factory,
    protocol,
):
    emu, robot = limp_robot(emulator_factory, robot_factory, protocol, use_temperature=True)
    rng = np.random.default_rng(9)
    for kind, errors in PERSISTENT.items():
        emu.set_joint_angles_deg(random_pose(robot.hand, rng))
        emu.faults = [FaultSpec(kind, rate=1.0, motor=9)]
        with pytest.raises(errors, match=r"motor 9 \(ring_mcp_flex\)"):
            robot.get_observation()
        emu.faults = []
        obs = robot.get_observation()  # the servo is healthy again: the next read is right
        assert np.abs(positions(obs, robot) - emu.joint_angles_deg()).max() <= 1.01 * tick_deg(emu)
    # A servo whose every reply is late (beyond the timeout) is slow, not broken: its late
    # replies to this transaction's requests are taken.
    emu.set_joint_angles_deg(random_pose(robot.hand, rng))
    emu.faults = [FaultSpec("late", rate=1.0, motor=9, delay_ms=late_delay_ms(robot) + 4)]
    before = robot.bus.stats.per_motor.get(9, MotorErrors()).timeouts
    obs = robot.get_observation()
    assert np.abs(positions(obs, robot) - emu.joint_angles_deg()).max() <= 1.01 * tick_deg(emu)
    assert robot.bus.stats.per_motor[9].timeouts > before
    # With on_servo_error=warn a flagged but valid reply comes back, flags kept.
    robot.bus.options.on_servo_error = "warn"
    emu.faults = [FaultSpec("error_bits", rate=1.0, motor=9, bits=("overload",))]
    obs = robot.get_observation()
    assert np.abs(positions(obs, robot) - emu.joint_angles_deg()).max() <= 1.01 * tick_deg(emu)
    assert "overload" in robot.bus.stats.servo_errors[9]


@pytest.mark.parametrize("call", ["get_observation", "send_action"])
def test_every_call_after_a_lost_port_is_port_lost_error(
    emulator_factory,
    robot_factory,
    protocol,
    call,
):
    emu, robot = limp_robot(emulator_factory, robot_factory, protocol)
    emu.faults = [FaultSpec("disconnect", rate=1.0)]
    with pytest.raises(PortLostError):
        robot.get_observation()  # the read during which the cable is pulled
    for _ in range(3):
        with pytest.raises(PortLostError, match=re.escape(emu.port)):
            if call == "get_observation":
                robot.get_observation()
            else:
                robot.send_action({"index_pip.pos": 1.0})


def test_disconnect_after_a_lost_port_releases_it(emulator_factory, robot_factory, caplog):
    emu, robot = limp_robot(emulator_factory, robot_factory, "feetech-sts")
    emu.faults = [FaultSpec("disconnect", rate=1.0)]
    with pytest.raises(PortLostError):
        robot.get_observation()
    robot.disconnect()  # tries torque off, says it could not, releases the port
    assert not robot.bus.is_connected
    assert "torque off failed" in caplog.text and emu.port in caplog.text


def test_killing_the_emulator_mid_loop_is_port_lost_error(tmp_path):
    """``dexhand emulate`` killed while the robot loops: PortLostError, then a clean disconnect."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    cmd = [sys.executable, "-m", "dexhand", "emulate", "--protocol", "feetech-sts"]
    cmd += ["--calibration-dir", str(tmp_path), "--id", "emu"]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env
    )
    try:
        port = proc.stdout.readline().strip()
        robot = DexHand(DexHandConfig(port=port, id="emu", calibration_dir=tmp_path))
        robot.connect()
        action = {f"{j}.pos": 0.0 for j in robot.hand.joint_names}
        errors = []
        for step in range(200):
            if step == 20:
                proc.kill()
                proc.wait(timeout=10)
            try:
                robot.get_observation()
                robot.send_action(action)
            except PortLostError as err:
                errors.append(err)
                if len(errors) == 3:
                    break
            assert step < 40, "the loop went on after the emulator was killed"
        assert len(errors) == 3 and all(port in str(e) for e in errors)
        robot.disconnect()
        assert not robot.bus.is_connected
    finally:
        proc.kill()
        proc.wait(timeout=10)


# -- one-motor transactions (SCS: no sync read) ---------------------------------------------------


def _first_reply_of(emu, sid: int, monkeypatch) -> None:
    """Only the first reply of servo ``sid`` gets the emulator's faults; later ones are clean."""
    original = emu._reply

    def reply(motor, params, extra_error=0):
        original(motor, params, extra_error)
        if motor == sid:
            emu.faults = []

    monkeypatch.setattr(emu, "_reply", reply)


def _late_replies_of(emu, sid: int, delays: list[float], monkeypatch) -> None:
    """Servo ``sid``'s next replies come ``delays`` ms late, one each; then none is late."""
    delays = list(delays)
    emu.faults = [FaultSpec("late", rate=1.0, delay_ms=delays.pop(0), motor=sid)]
    original = emu._reply

    def reply(motor, params, extra_error=0):
        original(motor, params, extra_error)
        if motor == sid:
            emu.faults = [FaultSpec("late", rate=1.0, delay_ms=d, motor=sid) for d in delays[:1]]
            del delays[:1]

    monkeypatch.setattr(emu, "_reply", reply)


@pytest.mark.parametrize("next_motor", [3, 4])
def test_a_reply_still_owed_never_answers_the_next_read(emulator_factory, monkeypatch, next_motor):
    """SCS, motor 3: its Present_Position reply comes 80 ms late, past the first late window
    (margin 40 ms: window until about 60 ms), so it is asked again; the late reply is taken in
    the second round, and the re-ask's own reply, 10 ms late, is still owed when the read
    returns. It comes during the next read, of Goal_Position (also 2 bytes), answered 5 ms
    late: from the same motor that read must return the goal, not the position the owed reply
    holds (the motor is pinged first and what comes before the ping's answer is dropped);
    from motor 4 the owed reply is known by its ID and dropped (no restart).
    """
    from test_bus import checked_bus

    emu = emulator_factory("feetech-scs")
    bus = checked_bus(emu, timeout_margin_ms=40, guard_ms=50)
    bus.disable_torque()
    emu.set_joint_angles_deg(np.full(16, 30.0))  # torque off: Present moved, Goal stayed
    goal, present = emu.register(next_motor, "Goal_Position"), emu.present_ticks(3)
    assert abs(goal - emu.present_ticks(next_motor)) > 100
    _late_replies_of(emu, 3, [80.0, 10.0, 5.0], monkeypatch)
    assert bus.read("Present_Position", "index_pip", normalize=False) == present
    assert bus.stats.per_motor[3].timeouts == 1  # asked twice
    motor = bus.name_of(next_motor)
    assert bus.read("Goal_Position", motor, normalize=False) == goal
    assert bus.stats.bad_replies == 0  # no reply taken for another, no restart


def test_a_reply_later_than_every_window_never_answers_the_next_read(
    emulator_factory,
    monkeypatch,
    protocol,
):
    """Motor 9 answers its next two replies 60 ms late, later than every window at a 5 ms
    margin: the read of Present_Position takes the first one after five re-asks, and the second
    (of the same read) queues ahead of the re-asks' replies past the carried time. The next read,
    of Goal_Position (same size), gets the goal: the motor is pinged first and what it sends
    before the ping's answer is dropped (before, a stale position was taken for the goal, as
    one servo's firmware-major byte for its firmware-minor at connect)."""
    from test_bus import checked_bus

    emu = emulator_factory(protocol)
    bus = checked_bus(emu, timeout_margin_ms=5.0)
    bus.disable_torque()
    emu.set_joint_angles_deg(np.full(16, 30.0))  # torque off: Present moved, Goal stayed
    goal, present = emu.register(9, "Goal_Position"), emu.present_ticks(9)
    assert abs(goal - present) > 100
    _late_replies_of(emu, 9, [60.0, 60.0], monkeypatch)
    motor = bus.name_of(9)
    assert bus.read("Present_Position", motor, normalize=False) == present
    assert bus.read("Goal_Position", motor, normalize=False) == goal
    assert bus._behind == {} and bus.stats.bad_replies == 0  # in order again, no restart
    assert bus.read("Goal_Position", motor, normalize=False) == goal


def _scs_read_with_fault(
    emulator_factory,
    monkeypatch,
    fault: str,
    margin_ms: float,
    guard_ms: float = 1.0,
    late_by_ms: float = 0.0,
    observation: bool = False,
):
    """An SCS checked bus whose motor 9 gets ``fault`` on its first reply only (a late one
    comes ``late_by_ms`` after its timeout); one read of every servo's Present_Position, one
    motor at a time (``observation``: the robot's read, ``read_registers``), checked against
    the emulator. Returns (emulator, bus, seconds the read took, motor IDs asked in order)."""
    from test_bus import checked_bus, read_positions

    emu = emulator_factory("feetech-scs")
    bus = checked_bus(emu, timeout_margin_ms=margin_ms, guard_ms=guard_ms)
    bus.disable_torque()
    emu.set_joint_angles_deg(np.full(16, 15.0))
    truth = {i: emu.present_ticks(i) for i in bus.ids}
    delay_ms = bus.line.wire_ms(8 + bus._status_overhead + 2) + margin_ms + late_by_ms
    emu.faults = [FaultSpec(fault, rate=1.0, motor=9, delay_ms=delay_ms)]
    _first_reply_of(emu, 9, monkeypatch)
    asked: list[int] = []
    tx = bus._tx_instruction
    monkeypatch.setattr(bus, "_tx_instruction", lambda i, *a: asked.append(i) or tx(i, *a))
    t0 = time.monotonic()
    if observation:
        got = bus.read_registers(["Present_Position"])["Present_Position"]
    else:
        got = read_positions(bus, emu)
    elapsed = time.monotonic() - t0
    assert got == truth
    emu.set_joint_angles_deg(np.full(16, -15.0))
    again = read_positions(bus, emu)  # the next read, after the carried replies' time: clean
    assert again == {i: emu.present_ticks(i) for i in bus.ids}
    return emu, bus, elapsed, asked


@pytest.mark.parametrize("observation", [False, True], ids=["read", "observation"])
def test_a_cut_reply_of_one_motor_is_asked_again_at_its_deadline(
    emulator_factory,
    monkeypatch,
    observation,
):
    """SCS: half a reply came, so its motor answered; it is asked again at the deadline, not
    after a late window as well (margin 300 ms: a late window would add 150 ms). In the
    observation's two passes the cut bytes are dropped with the first try: left in the buffer,
    they made the next motor's read drain the line and wait out its whole timeout (+450 ms)."""
    _, bus, elapsed, _ = _scs_read_with_fault(
        emulator_factory, monkeypatch, "truncate", 300, observation=observation
    )
    assert bus.stats.per_motor[9].bad_replies == 1
    assert 0.3 <= elapsed < 0.3 + 0.075, f"the read took {elapsed * 1000:.0f} ms"


def test_a_lost_reply_of_one_motor_does_not_hold_up_the_others(emulator_factory, monkeypatch):
    """SCS: motor 9's reply is lost once; after its re-ask the reply still owed is carried (the
    next motors know it by its ID) instead of waited out in a quiet guard after motor 9's read
    (guard 200 ms here, margin 20 ms: lost reply + late window about 30 ms)."""
    _, bus, elapsed, _ = _scs_read_with_fault(emulator_factory, monkeypatch, "drop", 20, 200)
    assert bus.stats.per_motor[9].timeouts == 1
    assert elapsed < 0.030 + 0.100, f"the read took {elapsed * 1000:.0f} ms"


@pytest.mark.parametrize("fault", ["drop", "late"])
def test_scs_asks_a_failed_motor_again_after_the_others(emulator_factory, monkeypatch, fault):
    """SCS observation read, motor 9's first reply lost (or late by 30 ms, past its 100 ms
    timeout): the other 15 motors are asked while it may still come. Lost, it is asked again
    after them at once; late, its reply comes during motor 10's read, known by its ID and kept
    as motor 9's answer (it answers this same read), so nothing is asked again. Either way no
    restart, no wrong value, and the read costs at most the timeout plus a late window."""
    _, bus, elapsed, asked = _scs_read_with_fault(
        emulator_factory, monkeypatch, fault, 100, late_by_ms=30, observation=True
    )
    again = [9] if fault == "drop" else []
    assert asked[: 16 + len(again)] == [*bus.ids, *again]
    assert bus.stats.late_taken == (fault == "late")
    assert bus.stats.per_motor[9].timeouts == 1 and bus.stats.failures == 0
    assert bus.stats.bad_replies == 0  # the late reply was dropped by ID, not by a restart
    assert elapsed < (100 + 50 + 40) / 1000, f"the read took {elapsed * 1000:.0f} ms"


def test_scs_a_lost_reply_is_not_waited_for_at_the_motors_next_read(
    emulator_factory,
    monkeypatch,
):
    """SCS observation, motor 9's first reply lost (margin 100 ms): it is asked again after
    the others. At the next observation that reply is still owed: motor 9 is pinged (one round
    trip) instead of its read waiting out the 50 ms late window the first try skipped (at 5 %
    lost replies that wait cost 3 ms per lost reply), and nothing stale is taken."""
    from test_bus import checked_bus

    from dexhand.robots.bus.protocol import PING

    emu = emulator_factory("feetech-scs")
    bus = checked_bus(emu, timeout_margin_ms=100.0)
    bus.disable_torque()
    emu.set_joint_angles_deg(np.full(16, 15.0))
    emu.faults = [FaultSpec("drop", rate=1.0, motor=9)]
    _first_reply_of(emu, 9, monkeypatch)
    first = bus.read_registers(["Present_Position"])["Present_Position"]
    assert first == {i: emu.present_ticks(i) for i in bus.ids}
    emu.set_joint_angles_deg(np.full(16, -5.0))
    pinged: list[int] = []
    tx = bus._tx_instruction

    def instruction(motor_id, inst, *args):
        if inst == PING:
            pinged.append(motor_id)
        return tx(motor_id, inst, *args)

    monkeypatch.setattr(bus, "_tx_instruction", instruction)
    start = time.monotonic()
    got = bus.read_registers(["Present_Position"])["Present_Position"]
    elapsed = time.monotonic() - start
    assert got == {i: emu.present_ticks(i) for i in bus.ids}
    assert pinged == [9] and bus.stats.bad_replies == 0
    assert elapsed < 0.020, f"the next observation took {elapsed * 1000:.0f} ms"


def test_scs_a_late_reply_past_its_carried_time_is_still_known_by_its_id(
    emulator_factory,
    monkeypatch,
):
    """SCS observation read, motors 9 and 10 both answer their first try 15 ms past the 40 ms
    timeout. The servos answer in turn, so motor 10 hears its request only once motor 9's late
    reply is out (15 ms after it was sent) and answers at about 110 ms, past its carried time
    (about 101 ms), during motor 11's read. It is still motor 10's owed reply, known by its ID:
    kept as its answer to this read, with no restart (before, the line was drained and motor 11
    asked again: 10 ms of quiet per such pair at 5 % late replies) and nobody asked twice."""
    from test_bus import checked_bus

    emu = emulator_factory("feetech-scs")
    margin_ms = 40.0
    bus = checked_bus(emu, timeout_margin_ms=margin_ms)
    bus.disable_torque()
    emu.set_joint_angles_deg(np.full(16, 15.0))
    truth = {i: emu.present_ticks(i) for i in bus.ids}
    delay_ms = bus.line.wire_ms(8 + bus._status_overhead + 2) + margin_ms + 15.0
    emu.faults = [FaultSpec("late", rate=1.0, motor=m, delay_ms=delay_ms) for m in (9, 10)]
    original, answered = emu._reply, set()

    def reply(motor, params, extra_error=0):  # the first reply of each is late, then none
        original(motor, params, extra_error)
        answered.add(motor)
        emu.faults = [f for f in emu.faults if f.motor not in answered]

    monkeypatch.setattr(emu, "_reply", reply)
    asked: list[int] = []
    tx = bus._tx_instruction
    monkeypatch.setattr(bus, "_tx_instruction", lambda i, *a: asked.append(i) or tx(i, *a))
    assert bus.read_registers(["Present_Position"])["Present_Position"] == truth
    assert asked == bus.ids  # each asked once: both late replies answered this read
    assert bus.stats.late_taken == 2
    assert bus.stats.bad_replies == 0 and bus.stats.stale_bytes == 0


def test_motors_behind_whose_owed_replies_come_first_need_no_ping(
    emulator_factory,
    monkeypatch,
    protocol,
):
    """Motors 3, 4 and 5 are behind by one reply each (the end of an earlier read that gave up
    on them); their owed replies come while motor 3 is pinged. Those of 4 and 5 are counted off
    there, so only motor 3 is pinged (before, every behind motor was pinged in turn, and the
    others' replies made the line suspect: at 5 % late replies a Dynamixel observation after
    such a read took 28 ms)."""
    from test_bus import checked_bus, read_positions

    from dexhand.robots.bus.emulator_packets import status_packet
    from dexhand.robots.bus.protocol import PING

    emu = emulator_factory(protocol)
    bus = checked_bus(emu, timeout_margin_ms=5.0)
    emu.set_joint_angles_deg(np.full(16, 10.0))
    stale = [status_packet(protocol == "dynamixel", m, 0, b"\x00\x08") for m in (3, 4, 5)]
    bus._behind.update({3: 1, 4: 1, 5: 1})
    pinged: list[int] = []
    tx = bus._tx_instruction

    def instruction(motor_id, inst, *args):
        if inst == PING:
            pinged.append(motor_id)
            for pkt in stale:  # the owed replies arrive ahead of the ping's answer
                emu._send(pkt)
        return tx(motor_id, inst, *args)

    monkeypatch.setattr(bus, "_tx_instruction", instruction)
    assert read_positions(bus, emu) == {i: emu.present_ticks(i) for i in bus.ids}
    assert pinged == [3]
    assert bus._behind == {} and bus.stats.bad_replies == 0


def test_the_late_window_allows_for_the_adapters_latency(emulator_factory, monkeypatch):
    """An adapter that hands over each reply 15 ms after the servo sent it (a USB adapter's
    latency timer): a reply 1 ms past its 20 ms timeout arrives 16 ms past it, after a late
    window of 10 ms. The window starts the latency the prompt replies showed later, so the
    late reply is taken there instead of the motor being asked again. (The times leave 8 ms
    for a loaded host's scheduling: at 3 ms of latency and 2.5 ms windows, a CI run missed.)"""
    from test_bus import checked_bus

    emu = emulator_factory("feetech-sts")
    bus = checked_bus(emu, timeout_margin_ms=20.0)
    send = emu._send
    monkeypatch.setattr(emu, "_send", lambda data: (time.sleep(0.015), send(data)))
    for motor in list(bus.motors) * 2:  # prompt replies: the line learns its latency
        bus.read("Present_Position", motor, normalize=False)
    assert 0.013 < bus.line.reply_lag_s < 0.025
    delay_ms = bus.line.wire_ms(8 + bus._status_overhead + 2) + 20.0 + 1.0
    _late_replies_of(emu, 3, [delay_ms], monkeypatch)
    retries = bus.stats.retries
    assert bus.read("Present_Position", "index_pip", normalize=False) == emu.present_ticks(3)
    assert bus.stats.retries == retries and bus.stats.per_motor[3].timeouts == 1


def test_scs_keeps_a_late_reply_already_buffered_when_the_next_motor_starts(
    emulator_factory,
    monkeypatch,
):
    """Motor 9's reply comes 5 ms past its timeout and is in the buffer before motor 10 is
    asked (10 ms later, as on a loaded host): motor 10's read takes it as motor 9's answer
    instead of flushing it away, so motor 9 is not asked again."""
    from test_bus import checked_bus

    emu = emulator_factory("feetech-scs")
    bus = checked_bus(emu, timeout_margin_ms=20)
    bus.disable_torque()
    emu.set_joint_angles_deg(np.full(16, 25.0))
    truth = {i: emu.present_ticks(i) for i in bus.ids}
    delay_ms = bus.line.wire_ms(8 + bus._status_overhead + 2) + 20 + 5
    emu.faults = [FaultSpec("late", rate=1.0, motor=9, delay_ms=delay_ms)]
    _first_reply_of(emu, 9, monkeypatch)
    asked: list[int] = []
    tx, read = bus._tx_instruction, bus.read_block
    monkeypatch.setattr(bus, "_tx_instruction", lambda i, *a: asked.append(i) or tx(i, *a))

    def slow_read(motor_id, *args, **kwargs):
        if motor_id == 10 and not asked.count(10):
            time.sleep(0.010)  # motor 9's late reply lands in the buffer meanwhile
        return read(motor_id, *args, **kwargs)

    monkeypatch.setattr(bus, "read_block", slow_read)
    assert bus.read_registers(["Present_Position"])["Present_Position"] == truth
    assert asked == bus.ids and bus.stats.late_taken == 1
