"""The 16-servo robot loop over an emulator process: against lerobot's plain bus, and under faults.

The emulator runs in its own process (forked here; ``dexhand emulate`` serves the same class),
so the rates measure the client. Per protocol:

* ``plain_lerobot_hz``: lerobot's own bus doing the robot's traffic (read Present_Position of
  16 servos: one sync read, or 16 reads on SCS; then a sync write of the same Goal_Position
  ticks), torque on; ``checked_bus_hz``: DexHand's checked bus doing it through lerobot's API;
  ``robot_loop_hz``: the whole robot, ``get_observation`` + ``send_action``. Rounds alternate
  and the best of each is kept (load on the host is noise); ``robot_vs_plain`` is the ratio
  of the bests (goal >= 0.8), ``robot_vs_plain_median`` the ratio of the medians.
* ``faults_5pct``: the robot loop rate and the observations that raised with 5 % of replies
  affected by each fault, from connect on, with a low-latency adapter's 5 ms timeout margin and
  late replies 2 ms beyond the timeout (the fault matrix of ``tests/robots/test_robot_faults.py``);
  ``faults_per_observation`` counts what the emulator injected (a seeded draw; 500
  observations, as 200 gave rates 10 % apart from run to run), and ``late.bound_hz`` is the rate
  no client can beat: the fault-free loop plus the time late replies held the line.
* ``issue10_table``: issue 10's table again: 16 STS servos, 200 observations, 5 % of replies,
  the robot's default configuration, late = 80 ms.

``wire_*`` is what the traffic costs on a real 1 Mbps bus (10 bits per byte, no return delay):
the upper bound of the loop rate on hardware.
"""

from __future__ import annotations

import multiprocessing
import os
import statistics
import tempfile
import time
from pathlib import Path

N_SERVOS = 16
BAUD = 1_000_000
SECONDS = float(os.environ.get("DEXHAND_BENCH_BUS_S", "1.0"))
ROUNDS = 5
FAULT_OBS = 500
MATRIX_MARGIN_MS = 5.0
REPLY_FAULTS = ("drop", "corrupt", "truncate", "late", "error_bits")
PROTOCOLS = ("feetech-sts", "feetech-scs", "dynamixel")


def wire_bytes(protocol: str, n: int = N_SERVOS) -> int:
    """Bytes on the wire for one read of Present_Position + one sync write of Goal_Position."""
    if protocol == "dynamixel":  # 4-byte positions; 10-byte header+CRC frame, 11-byte status
        read = (14 + n) + n * (11 + 4)
        write = 14 + n * (1 + 4)
    elif protocol == "feetech-sts":  # sync read, 2-byte positions
        read = (8 + n) + n * (6 + 2)
        write = 8 + n * (1 + 2)
    else:  # feetech-scs: no sync read, one READ (8 bytes) and one reply per servo
        read = n * (8 + 6 + 2)
        write = 8 + n * (1 + 2)
    return read + write


def _serve(protocol: str, faults: list, seed: int, conn) -> None:
    from dexhand.robots.bus.emulator import ServoEmulator

    emu = ServoEmulator(protocol, faults=faults, seed=seed).start()
    conn.send((emu.port, emu.true_calibration()))
    while conn.recv() == "faults":  # what was injected so far, on request
        conn.send({**emu.stats.faults, "held_s": emu.stats.held_s})


class _Emulator:
    """An emulator in a child process: ``with _Emulator(...) as (port, cal_dir, robot_id)``."""

    def __init__(self, protocol: str, faults: list | None = None, seed: int = 1):
        self.args = (protocol, faults or [], seed)
        self.tmp = tempfile.TemporaryDirectory()

    def __enter__(self) -> tuple[str, Path, str]:
        import json

        ctx = multiprocessing.get_context("fork")
        parent, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(*self.args, child), daemon=True)
        self.proc.start()
        self.conn = parent
        port, cal = parent.recv()
        cal_dir = Path(self.tmp.name)
        (cal_dir / "bench.json").write_text(json.dumps(cal))
        return port, cal_dir, "bench"

    def faults(self) -> dict[str, float]:
        """Faults the emulator injected so far, by kind, and ``held_s`` (late replies' wait)."""
        self.conn.send("faults")
        return self.conn.recv()

    def __exit__(self, *exc) -> None:
        self.proc.kill()
        self.proc.join(timeout=10)
        self.tmp.cleanup()


def _loop_hz(step, seconds: float = SECONDS) -> float:
    for _ in range(20):
        step()
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        step()
        n += 1
    return n / (time.perf_counter() - start)


def _plain_bus(protocol: str, port: str, motors: dict):
    from lerobot.motors.dynamixel import DynamixelMotorsBus
    from lerobot.motors.feetech import FeetechMotorsBus

    from dexhand.robots.bus.protocol import FEETECH_PROTOCOL

    if protocol == "dynamixel":
        return DynamixelMotorsBus(port, motors)
    return FeetechMotorsBus(port, motors, None, FEETECH_PROTOCOL[protocol])


def _bus_step(bus, protocol: str, goals: dict[str, int]):
    names = list(bus.motors)

    def step() -> None:
        if protocol == "feetech-scs":
            {m: bus.read("Present_Position", m, normalize=False) for m in names}
        else:
            bus.sync_read("Present_Position", normalize=False)
        bus.sync_write("Goal_Position", goals, normalize=False)

    return step


def _robot(port: str, cal_dir: Path, robot_id: str, protocol: str, **config):
    from dexhand.robots.real.dexhand_robot import DexHand, DexHandConfig

    return DexHand(
        DexHandConfig(port=port, protocol=protocol, id=robot_id, calibration_dir=cal_dir, **config)
    )


def _measure_bus(make, protocol: str, goals: dict[str, int]) -> float | None:
    """Loop rate of a bus built by ``make``; None when lerobot's bus itself gave up (load)."""
    bus = make()
    bus.connect()
    try:
        return _loop_hz(_bus_step(bus, protocol, goals))
    except ConnectionError:
        return None
    finally:
        bus.disconnect(disable_torque=False)


def robot_vs_plain(protocol: str) -> dict:
    from dexhand.robots.bus.factory import make_bus

    rates: dict[str, list[float]] = {"plain": [], "checked": [], "robot": []}
    plain_gave_up = 0
    with _Emulator(protocol) as (port, cal_dir, robot_id):
        robot = _robot(port, cal_dir, robot_id, protocol, disconnect_behavior="hold")
        action = {f"{j}.pos": 0.0 for j in robot.hand.joint_names}
        motors = robot.bus.motors
        for _ in range(ROUNDS):  # alternate: the host's load is noise
            robot.connect()  # torque on, holding the pose: the servos work in all three
            robot.send_action(action)
            rates["robot"].append(
                _loop_hz(lambda: (robot.get_observation(), robot.send_action(action)))
            )
            ticks = robot.bus.read_registers(["Goal_Position"])["Goal_Position"]
            goals = {robot.bus.name_of(i): t for i, t in ticks.items()}
            stats = robot.bus.stats
            robot.disconnect()
            plain = _measure_bus(lambda: _plain_bus(protocol, port, motors), protocol, goals)
            if plain is None:
                plain_gave_up += 1
            else:
                rates["plain"].append(plain)
            checked = _measure_bus(lambda: make_bus(protocol, port, motors), protocol, goals)
            rates["checked"].append(checked or 0.0)
    best = {k: max(v) for k, v in rates.items()}
    median = {k: statistics.median(v) for k, v in rates.items()}
    nbytes = wire_bytes(protocol)
    wire_ms = nbytes * 10 / BAUD * 1000
    return {
        "plain_lerobot_hz": round(best["plain"], 1),
        "checked_bus_hz": round(best["checked"], 1),
        "robot_loop_hz": round(best["robot"], 1),
        "robot_vs_plain": round(best["robot"] / best["plain"], 3),
        "robot_vs_plain_median": round(median["robot"] / median["plain"], 3),
        "rounds_hz": {k: [round(x) for x in v] for k, v in rates.items()},
        "plain_rounds_that_raised": plain_gave_up,
        "robot_retries": stats.retries,
        "wire_bytes_per_loop": nbytes,
        "wire_ms_per_loop_1mbps": round(wire_ms, 3),
        "wire_limit_hz_1mbps": round(1000 / wire_ms, 1),
    }


def _late_delay_ms(robot) -> float:
    """2 ms beyond the timeout of the robot's observation read (positions only)."""
    bus = robot.bus
    _, block = bus._register_span("Present_Position")
    if bus.has_sync_read:
        n_out = (14 if robot.family == "dynamixel" else 8) + N_SERVOS
        n_back = N_SERVOS * (bus._status_overhead + block)
    else:
        n_out, n_back = 8, bus._status_overhead + block
    return bus.line.wire_ms(n_out + n_back) + bus.options.timeout_margin_ms + 2.0


def faulty_loop(protocol: str, kind: str | None, n_obs: int, delay_ms: float | None, **config):
    """Robot loop under one fault at 5 % from connect on: observations that raised, rate."""
    from dexhand.robots.bus.emulator_faults import FaultSpec
    from dexhand.robots.bus.errors import BusError, ServoStatusError

    if delay_ms is None:  # sized from a robot of the same config (it needs no port for that)
        with tempfile.TemporaryDirectory() as tmp:
            delay_ms = _late_delay_ms(_robot("/dev/null", Path(tmp), "probe", protocol, **config))
    delay = delay_ms
    faults = [FaultSpec(kind, rate=0.05, delay_ms=delay, bits=("overheat",))] if kind else []
    emulator = _Emulator(protocol, faults)
    with emulator as (port, cal_dir, robot_id):
        robot = _robot(port, cal_dir, robot_id, protocol, **config)
        try:
            robot.connect()
        except (BusError, ServoStatusError) as err:
            return {"connect": f"{type(err).__name__}: {str(err)[:160]}"}
        action = {f"{j}.pos": 0.0 for j in robot.hand.joint_names}
        raised = 0
        before = emulator.faults()
        start = time.perf_counter()
        for _ in range(n_obs):
            try:
                robot.get_observation()
            except (BusError, ServoStatusError):
                raised += 1
            robot.send_action(action)
        hz = n_obs / (time.perf_counter() - start)
        after = emulator.faults()
        robot.disconnect()
    out = {"observations": n_obs, "raised": raised, "loop_hz": round(hz, 1)}
    if kind:  # faults drawn per reply: retries and pings draw too
        injected = after.get(kind, 0) - before.get(kind, 0)
        out["faults_per_observation"] = round(injected / n_obs, 3)
    if kind == "late":
        out["late_ms"] = round(delay, 1)
        held_s = after["held_s"] - before["held_s"]
        out["held_ms_per_observation"] = round(held_s / n_obs * 1e3, 2)
    return out


def late_bound_hz(none: dict, late: dict) -> float:
    """The loop rate if the late replies cost only their hold of the line (the emulator sends
    nothing while it waits) and the rest of the loop what it costs without faults."""
    return round(1.0 / (1.0 / none["loop_hz"] + late["held_ms_per_observation"] / 1e3), 1)


def run() -> dict:
    out: dict = {"servos": N_SERVOS, "seconds_per_measure": SECONDS, "rounds": ROUNDS}
    for protocol in PROTOCOLS:
        out[protocol] = robot_vs_plain(protocol)
        matrix = {
            kind or "none": faulty_loop(
                protocol, kind, FAULT_OBS, None, timeout_margin_ms=MATRIX_MARGIN_MS
            )
            for kind in (None, *REPLY_FAULTS)
        }
        matrix["late"]["bound_hz"] = late_bound_hz(matrix["none"], matrix["late"])
        out[protocol]["faults_5pct"] = matrix
    out["issue10_table"] = {
        kind or "none": faulty_loop("feetech-sts", kind, 200, 80.0)
        for kind in (None, "corrupt", "drop", "late", "truncate", "error_bits")
    }
    out["target"] = "robot_vs_plain >= 0.8 for every protocol"
    out["meets_target"] = all(out[p]["robot_vs_plain"] >= 0.8 for p in PROTOCOLS)
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
