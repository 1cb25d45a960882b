"""16-servo read+write loop rate over ``dexhand emulate``: lerobot's plain bus vs DexHand's.

The emulator runs in its own process (as a user runs it), so the rate measures the client.
For each protocol: plain lerobot bus (sync read or 16 reads, then a sync write of
Goal_Position), the checked bus doing the same, and the whole ``dexhand`` robot
(``get_observation`` + ``send_action``). ``overhead_pct`` is the checked bus's cost over the
plain one (target < 20 %). ``wire_*`` is what the same traffic costs on a real 1 Mbps bus
(10 bits per byte, no return delay): the upper bound of the loop rate on hardware.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

N_SERVOS = 16
BAUD = 1_000_000
SECONDS = float(os.environ.get("DEXHAND_BENCH_BUS_S", "1.0"))
ROUNDS = 5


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


def _start_emulator(protocol: str, cal_dir: Path) -> tuple[subprocess.Popen, str]:
    cmd = [sys.executable, "-m", "dexhand", "emulate", "--protocol", protocol]
    cmd += ["--calibration-dir", str(cal_dir), "--id", protocol]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env
    )
    port = proc.stdout.readline().strip()
    if not port:
        proc.kill()
        raise RuntimeError(f"dexhand emulate --protocol {protocol} printed no port")
    deadline = time.monotonic() + 10
    while not (cal_dir / f"{protocol}.json").is_file() and time.monotonic() < deadline:
        time.sleep(0.05)
    return proc, port


def _loop_hz(step, seconds: float = SECONDS) -> float:
    for _ in range(20):
        step()
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        step()
        n += 1
    return n / (time.perf_counter() - start)


def _bus_step(bus, protocol: str):
    names = list(bus.motors)

    def step() -> None:
        if protocol == "feetech-scs":
            pos = {m: bus.read("Present_Position", m, normalize=False) for m in names}
        else:
            pos = bus.sync_read("Present_Position", normalize=False)
        bus.sync_write("Goal_Position", pos, normalize=False)

    return step


def _motors(hand, model: str) -> dict:
    from lerobot.motors import Motor, MotorNormMode

    return {
        n: Motor(i, model, MotorNormMode.DEGREES)
        for n, i in zip(hand.joint_names, hand.servo_ids, strict=True)
    }


def bench_protocol(protocol: str, cal_dir: Path) -> dict:
    from lerobot.motors.dynamixel import DynamixelMotorsBus
    from lerobot.motors.feetech import FeetechMotorsBus

    from dexhand.robots.bus.factory import make_bus
    from dexhand.robots.bus.protocol import FEETECH_PROTOCOL
    from dexhand.robots.model.hand_config import load_hand_config
    from dexhand.robots.real.dexhand_robot import DexHand, DexHandConfig

    hand = load_hand_config()
    model = hand.servos[protocol].model
    proc, port = _start_emulator(protocol, cal_dir)
    try:
        plain_hz = checked_hz = 0.0
        for _ in range(ROUNDS):  # alternate, keep the best of each: load on the host is noise
            if protocol == "dynamixel":
                plain = DynamixelMotorsBus(port, _motors(hand, model))
            else:
                plain = FeetechMotorsBus(
                    port, _motors(hand, model), None, FEETECH_PROTOCOL[protocol]
                )
            plain.connect()
            plain_hz = max(plain_hz, _loop_hz(_bus_step(plain, protocol)))
            plain.disconnect(disable_torque=False)

            checked = make_bus(protocol, port, _motors(hand, model))
            checked.connect()
            checked_hz = max(checked_hz, _loop_hz(_bus_step(checked, protocol)))
            checked.disconnect(disable_torque=False)

        robot = DexHand(
            DexHandConfig(port=port, protocol=protocol, id=protocol, calibration_dir=cal_dir)
        )
        robot.connect()
        action = {f"{j}.pos": 0.0 for j in hand.joint_names}

        def robot_step() -> None:
            robot.get_observation()
            robot.send_action(action)

        robot_hz = _loop_hz(robot_step)
        stats = robot.bus.stats
        robot.disconnect()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    nbytes = wire_bytes(protocol)
    wire_ms = nbytes * 10 / BAUD * 1000
    return {
        "plain_lerobot_hz": round(plain_hz, 1),
        "checked_bus_hz": round(checked_hz, 1),
        "robot_loop_hz": round(robot_hz, 1),
        "overhead_pct": round(100 * (1 - checked_hz / plain_hz), 1),
        "robot_retries": stats.retries,
        "wire_bytes_per_loop": nbytes,
        "wire_ms_per_loop_1mbps": round(wire_ms, 3),
        "wire_limit_hz_1mbps": round(1000 / wire_ms, 1),
    }


def run() -> dict:
    out: dict = {"servos": N_SERVOS, "seconds_per_measure": SECONDS, "rounds": ROUNDS}
    with tempfile.TemporaryDirectory() as tmp:
        for protocol in ("feetech-sts", "feetech-scs", "dynamixel"):
            out[protocol] = bench_protocol(protocol, Path(tmp))
    out["target"] = "overhead_pct < 20 for every protocol"
    out["meets_target"] = all(
        out[p]["overhead_pct"] < 20 for p in ("feetech-sts", "feetech-scs", "dynamixel")
    )
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
