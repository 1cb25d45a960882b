"""The servo emulator: register semantics, motion model, fault specs and ``dexhand emulate``."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from lerobot.motors import Motor, MotorNormMode

from dexhand.robots.bus.checked_bus import BusOptions
from dexhand.robots.bus.emulator import ServoEmulator
from dexhand.robots.bus.emulator_faults import FaultSpec
from dexhand.robots.bus.errors import ServoStatusError
from dexhand.robots.bus.factory import make_bus


def _bus(emu):
    motors = {
        n: Motor(i, emu.model, MotorNormMode.DEGREES)
        for n, i in zip(emu.hand.joint_names, emu.hand.servo_ids, strict=True)
    }
    bus = make_bus(emu.protocol, emu.port, motors, BusOptions(timeout_margin_ms=50))
    bus.connect()
    return bus


def test_first_order_motion_toward_the_goal(emulator_factory):
    emu = emulator_factory("feetech-sts", tau_s=0.05)
    bus = _bus(emu)
    start = emu.present_ticks(1)
    bus.write("Torque_Enable", "index_mcp_flex", 1)
    bus.write("Goal_Position", "index_mcp_flex", start + 400, normalize=False)
    t0 = time.monotonic()
    time.sleep(0.05)
    moved = emu.present_ticks(1) - start
    elapsed = time.monotonic() - t0
    expected = 400 * (1 - math.exp(-elapsed / 0.05))
    assert abs(moved - expected) < 60  # one time constant: about 63 % of the way
    time.sleep(0.4)
    assert abs(emu.present_ticks(1) - (start + 400)) <= 1


def test_dynamixel_eeprom_is_locked_while_torque_is_on(emulator_factory):
    emu = emulator_factory("dynamixel")
    bus = _bus(emu)
    bus.write("Torque_Enable", "thumb_ip", 1)
    with pytest.raises(ServoStatusError, match=r"motor 16 \(thumb_ip\) reports access error"):
        bus.write("Homing_Offset", "thumb_ip", 10, normalize=False)
    bus.write("Torque_Enable", "thumb_ip", 0)
    bus.write("Homing_Offset", "thumb_ip", 10, normalize=False)
    assert emu.register(16, "Homing_Offset") == 10


def test_true_calibration_maps_ticks_to_joint_angles():
    for protocol in ("feetech-sts", "feetech-scs", "dynamixel"):
        emu = ServoEmulator(protocol, seed=3)
        cal = emu.true_calibration()
        assert list(cal) == emu.joint_names
        assert {c["drive_mode"] for c in cal.values()} == {0, 1}  # both mountings occur
        for c in cal.values():
            assert 0 <= c["range_min"] < c["range_max"] < emu.layout.resolution


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"kind": "jam"}, "unknown fault"),
        ({"kind": "missing"}, "needs a motor"),
        ({"kind": "drop", "rate": 2.0}, "rate must be in"),
        ({"kind": "error_bits", "bits": ("smoke",)}, "unknown error bits"),
    ],
)
def test_fault_spec_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        FaultSpec(**kwargs)


def test_emulate_command_serves_lerobot_calibrate(tmp_path: Path):
    """``dexhand emulate`` prints the port alone first; lerobot-calibrate finds the plugin."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    bin_dir = Path(sys.executable).parent
    emulate = [
        sys.executable,
        "-m",
        "dexhand.lerobot_ext.cli",
        "emulate",
        "--protocol",
        "feetech-sts",
    ]
    emulate += ["--calibration-dir", str(tmp_path / "emu"), "--id", "emu"]
    proc = subprocess.Popen(
        emulate, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    try:
        port = proc.stdout.readline().rstrip("\n")
        assert port.startswith("/dev/") and " " not in port
        cal_file = tmp_path / "emu" / "emu.json"
        assert len(json.loads(cal_file.read_text())) == 16
        out = subprocess.run(
            [
                str(bin_dir / "lerobot-calibrate"),
                "--robot.type=dexhand",
                f"--robot.port={port}",
                "--robot.id=hand",
                f"--robot.calibration_dir={tmp_path / 'cal'}",
                f"--robot.calibration_file={cal_file}",
                "--robot.timeout_margin_ms=200",  # plumbing test: tolerate a loaded host
                "--robot.retries=5",
            ],
            capture_output=True,
            text=True,
            env=env,
            stdin=subprocess.DEVNULL,
            timeout=120,
        )
        assert out.returncode == 0, out.stderr[-2000:]
        assert json.loads((tmp_path / "cal" / "hand.json").read_text()) == json.loads(
            cal_file.read_text()
        )
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_late_replies_of_one_sync_read_hold_the_line_once(emulator_factory):
    """Two servos 30 ms late in one sync read: both replies leave 30 ms after the request, so
    the line was held 30 ms, not 60 (the benchmark's bound on the loop rate counts this)."""
    emu = emulator_factory("feetech-sts")
    bus = _bus(emu)
    emu.faults = [FaultSpec("late", rate=1.0, delay_ms=30.0, motor=m) for m in (3, 4)]
    held = emu.stats.held_s
    start = time.monotonic()
    bus.sync_read("Present_Position", ["index_pip", "index_dip"], normalize=False)
    elapsed = time.monotonic() - start
    assert 0.025 < emu.stats.held_s - held <= elapsed < 0.055


def test_emulate_serves_behind_a_link_and_removes_it_when_stopped(tmp_path: Path):
    """``dexhand emulate --link L --fault reopen``: the port printed is the link (what a client
    opens, as a /dev/serial/by-id path), it names the pty, and it goes when the emulator does."""
    link = tmp_path / "by-id" / "usb-emu"
    cmd = [sys.executable, "-m", "dexhand.lerobot_ext.cli", "emulate", "--link", str(link)]
    cmd += ["--fault", "reopen", "--fault-rate", "0.001", "--outage-s", "0.5"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout.readline().strip() == str(link)
        assert link.is_symlink() and os.readlink(link).startswith("/dev/pts/")
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert not link.exists() and not link.is_symlink()
