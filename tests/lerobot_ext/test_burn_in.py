"""``dexhand burn-in`` on the emulator, seconds long: its summary, Ctrl-C, a recording."""

from __future__ import annotations

import json

import pytest

from dexhand.lerobot_ext.cli import main
from dexhand.lerobot_ext.commands import burn_in as burn_in_cmd

KEYS = {"observations", "wrong", "raised", "rate_hz_per_minute", "rss_mb_start", "rss_mb_end",
        "port_losses", "reconnects", "episodes_saved", "episodes_lost", "servos"}  # fmt: skip
SHORT = ["burn-in", "--emulate", "--port-loss-every", "1.5", "--outage-s", "0.2",
         "--fault", "drop", "--fault-rate", "0.02", "--reconnect-s", "3"]  # fmt: skip


def test_burn_in_summary_counts_reads_port_losses_and_servo_peaks(tmp_path):
    out = tmp_path / "s.json"
    assert main([*SHORT, "--minutes", "0.06", "--json", str(out)]) == 0
    s = json.loads(out.read_text())
    assert KEYS <= set(s) and s["stopped"] is None
    assert s["observations"] > 30 and s["wrong"] == 0  # about 1000 idle (3.6 s)
    assert s["port_losses"] >= 2 and s["reconnects"] == s["port_losses"]
    assert len(s["rate_hz_per_minute"]) == 1 and s["rate_hz_per_minute"][0] > 5
    assert s["rss_mb_end"] > 0 and s["episodes_saved"] == 0 and s["episodes_lost"] == 0
    assert len(s["servos"]) == 16
    assert all(p["peak_temperature_c"] >= 32 for p in s["servos"].values())


def test_ctrl_c_writes_the_summary_so_far(tmp_path, monkeypatch):
    """KeyboardInterrupt (what SIGINT raises in the main thread) 150 reads in."""
    make_bar = burn_in_cmd.progress

    def interrupting(tally, seconds):
        bar = make_bar(tally, seconds)

        def tick():
            if tally.observations == 150:
                raise KeyboardInterrupt

        tally.progress = tick
        return bar

    monkeypatch.setattr(burn_in_cmd, "progress", interrupting)
    out = tmp_path / "s.json"
    assert main([*SHORT, "--minutes", "5", "--json", str(out)]) == 0
    s = json.loads(out.read_text())
    assert s["stopped"].startswith("interrupted") and s["observations"] == 150
    assert KEYS <= set(s) and s["wrong"] == 0 and s["seconds"] < 60


def test_burn_in_recording_keeps_every_episode_it_saves_across_port_losses(tmp_path):
    pytest.importorskip("lerobot.datasets")
    out = tmp_path / "s.json"
    args = ["burn-in", "--emulate", "--port-loss-every", "2", "--outage-s", "0.2", "--fault",
            "drop", "--fault-rate", "0.02", "--minutes", "0.05", "--episode-s", "1",
            "--record", str(tmp_path / "burn"), "--json", str(out)]  # fmt: skip
    assert main(args) == 0
    s = json.loads(out.read_text())
    # a loss after the last read (the session finalising) has no read left to reconnect
    assert s["reconnects"] >= 1 and s["port_losses"] - s["reconnects"] <= 1
    assert s["episodes_saved"] == 3 and s["episodes_lost"] == 0
    assert s["episodes_rerecorded"] >= 1 and s["wrong"] == 0


def test_a_position_the_servo_never_held_is_counted_wrong(tmp_path):
    from dexhand.lerobot_ext.burn_in import Tally
    from dexhand.robots.bus.emulator import ServoEmulator
    from dexhand.robots.real.dexhand_robot import DexHand, DexHandConfig

    with ServoEmulator("feetech-sts", seed=2) as emu:
        cal = tmp_path / "cal.json"
        cal.write_text(json.dumps(emu.true_calibration()))
        robot = DexHand(DexHandConfig(port=emu.port, id="t", calibration_file=cal))
        robot.connect()
        try:
            tally = Tally(emulator=emu, tick_deg=1.0 / emu.layout.ticks_per_deg)
            for _ in range(3):
                tally.observe(robot, robot.get_observation)
            assert tally.wrong == 0 and tally.observations == 3

            def off_by_half_a_degree():
                obs = robot.get_observation()
                obs["ring_pip.pos"] += 0.5
                return obs

            tally.observe(robot, off_by_half_a_degree)
            assert tally.wrong == 1
        finally:
            robot.disconnect()
