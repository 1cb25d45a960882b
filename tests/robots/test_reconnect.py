"""A lost port that comes back, one that does not, and a recording across a loss.

The emulator's ``lose_port`` is an adapter reset: the pty closes, its by-id link goes, and after
the outage a new pty appears behind the same link (the robot is given the link, as a user gives
``/dev/serial/by-id/...``).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from bus_fixtures import FAST_TIMEOUT_MS, positions, tick_deg, true_goal_deg

from dexhand.robots.bus.emulator_faults import FaultSpec
from dexhand.robots.bus.errors import NoReplyError, PortLostError
from dexhand.robots.real import reconnect
from dexhand.robots.real.reconnect import PortGoneError

RECONNECT_S = 2.0  # for a port that never comes back
PATIENT_S = 10.0  # for one that does: it returns as soon as the port is back (a loaded host)
OUTAGE_S = 0.3


def linked_robot(
    emulator_factory, robot_factory, tmp_path: Path, protocol: str = "feetech-sts", wait_s=PATIENT_S
):
    emu = emulator_factory(protocol, seed=3, link=tmp_path / "by-id" / "usb-emu-A1")
    robot = robot_factory(
        emu, reconnect_s=wait_s, timeout_margin_ms=FAST_TIMEOUT_MS, max_relative_target=None
    )
    robot.connect()
    return emu, robot


def reset_once(emu, monkeypatch) -> None:
    """The next reply resets the port (the "reopen" fault), that one only."""
    lose = emu.lose_port

    def once(outage_s: float) -> None:
        emu.faults = []
        lose(outage_s)

    monkeypatch.setattr(emu, "lose_port", once)
    emu.faults = [FaultSpec("reopen", rate=1.0, outage_s=OUTAGE_S)]


def test_a_port_reset_mid_loop_reconnects_and_keeps_the_goal(
    emulator_factory, robot_factory, tmp_path, protocol, monkeypatch
):
    emu, robot = linked_robot(emulator_factory, robot_factory, tmp_path, protocol)
    goal = {f"{j}.pos": 20.0 for j in robot.hand.joint_names}
    sent = robot.send_action(goal)
    reset_once(emu, monkeypatch)
    start = time.monotonic()
    obs = robot.get_observation()  # lost during this read; reopened, re-checked, read again
    took = time.monotonic() - start
    assert emu.stats.port_losses == 1 and len(robot.keeper.losses) == 1
    assert OUTAGE_S <= took < PATIENT_S
    assert np.abs(positions(obs, robot) - emu.joint_angles_deg()).max() <= 1.01 * tick_deg(emu)
    # nothing was written meanwhile: the servos hold the goal sent before the loss
    want = np.array([sent[f"{j}.pos"] for j in robot.hand.joint_names])
    assert np.abs(true_goal_deg(emu) - want).max() <= 1.01 * tick_deg(emu)
    robot.send_action({k: 25.0 for k in goal})  # and the loop goes on
    assert not robot.keeper.losses[0].discarded_episode  # no recording: nothing to discard


def test_a_port_that_never_comes_back_is_a_named_error_after_reconnect_s(
    emulator_factory, robot_factory, tmp_path
):
    emu, robot = linked_robot(emulator_factory, robot_factory, tmp_path, wait_s=RECONNECT_S)
    emu.lose_port(float("inf"))
    start = time.monotonic()
    with pytest.raises(PortGoneError, match=r"did not come back within 2 s") as err:
        robot.get_observation()
    assert RECONNECT_S <= time.monotonic() - start < RECONNECT_S + 3.0  # one last try, loaded
    assert isinstance(err.value, PortLostError) and str(emu.port) in str(err.value)
    assert not robot.bus.is_connected  # the dead descriptor is released


def mute_for(emu, motor: int, seconds: float) -> None:
    """Servo ``motor`` stops answering now and comes back after ``seconds`` (a brown-out)."""
    emu.faults = [FaultSpec("missing", motor=motor)]
    threading.Timer(seconds, lambda: setattr(emu, "faults", [])).start()


def test_a_servo_silent_past_its_retries_is_waited_for_like_a_lost_port(
    emulator_factory, robot_factory, tmp_path
):
    """A read that fails all its attempts (a servo mute for 0.5 s) does not end the session:
    the port is reopened, the servos pinged and re-checked, the last goal written again (the
    mute servo missed it) and the read made again."""
    emu, robot = linked_robot(emulator_factory, robot_factory, tmp_path)
    robot.send_action({f"{j}.pos": 15.0 for j in robot.hand.joint_names})
    time.sleep(0.05)  # the goal write (no reply) has reached every servo
    mute_for(emu, motor=4, seconds=0.5)
    sent = robot.send_action({f"{j}.pos": 16.0 for j in robot.hand.joint_names})  # 4 misses it
    start = time.monotonic()
    obs = robot.get_observation()
    assert time.monotonic() - start >= 0.4  # it waited for the servo
    assert len(robot.keeper.losses) == 1 and emu.stats.port_losses == 0
    assert set(obs) >= {f"{j}.pos" for j in robot.hand.joint_names}
    want = np.array([sent[f"{j}.pos"] for j in robot.hand.joint_names])
    assert np.abs(true_goal_deg(emu) - want).max() <= 1.01 * tick_deg(emu)


def test_a_servo_that_stays_silent_is_named_after_reconnect_s(
    emulator_factory, robot_factory, tmp_path
):
    emu, robot = linked_robot(emulator_factory, robot_factory, tmp_path, wait_s=RECONNECT_S)
    emu.faults = [FaultSpec("missing", motor=4)]
    start = time.monotonic()
    with pytest.raises(NoReplyError, match=r"(?s)still not answering after 2 s.*motor 4") as err:
        robot.get_observation()
    assert RECONNECT_S <= time.monotonic() - start < RECONNECT_S + 3.0
    assert not isinstance(err.value, PortLostError)


def test_the_adapter_is_found_by_its_serial_number_when_its_path_changes(monkeypatch):
    class Info:
        def __init__(self, device: str, serial_number: str | None):
            self.device, self.serial_number = device, serial_number

    ports = [Info("/dev/ttyUSB0", "FT1234"), Info("/dev/ttyS0", None)]
    monkeypatch.setattr(reconnect.list_ports, "comports", lambda: ports)
    monkeypatch.setattr(reconnect.os.path, "exists", lambda p: p in [i.device for i in ports])
    assert reconnect.adapter_serial("/dev/ttyUSB0") == "FT1234"
    ports[0] = Info("/dev/ttyUSB1", "FT1234")  # the adapter reset and came back renamed
    assert reconnect.find_port("/dev/ttyUSB0", "FT1234") == "/dev/ttyUSB1"
    assert reconnect.find_port("/dev/ttyUSB0", "OTHER") is None
    assert reconnect.find_port("/dev/ttyUSB0", None) is None


# -- lerobot-record across a lost port ------------------------------------------------------------

FPS, EPISODES, EPISODE_S = 30, 3, 1.0
LOSS_AT_OBSERVATION = 45  # in episode 1 (each episode: 30 observations, no reset phase)


def record_across_a_loss(emulator_factory, tmp_path: Path, outage_s: float, wait_s: float):
    """lerobot-record (dexhand on the emulator, synthetic teleop, a virtual clock) whose port is
    lost at observation ``LOSS_AT_OBSERVATION``: (observations seen, robot, root, error)."""
    import lerobot.scripts.lerobot_record as script
    from bus_fixtures import write_true_calibration
    from pipeline_fixtures import record_args, run_native, virtual_clock

    from dexhand import lerobot_compat as compat

    emu = emulator_factory("feetech-sts", seed=5, link=tmp_path / "by-id" / "usb-emu-B2")
    write_true_calibration(emu, tmp_path, "emu")
    seen: list[np.ndarray] = []  # every observation the recorder got, in order
    robots = []

    def watch(robot):
        robots.append(robot)
        observe = robot.get_observation

        def get_observation():
            if len(seen) == LOSS_AT_OBSERVATION:
                emu.lose_port(outage_s)
            obs = observe()
            seen.append(positions(obs, robot).astype(np.float32))
            return obs

        robot.get_observation = get_observation
        return robot

    root = tmp_path / "rec"
    args = record_args(root, "pinch_index", EPISODES, EPISODE_S)
    args = [a for a in args if not a.startswith("--robot.type")]
    args += ["--robot.type=dexhand", f"--robot.port={emu.port}", "--robot.id=emu"]
    args += [f"--robot.calibration_dir={tmp_path}", f"--robot.reconnect_s={wait_s}"]
    args += [f"--robot.timeout_margin_ms={FAST_TIMEOUT_MS}", "--dataset.video=false"]
    error = None
    with virtual_clock(FPS), compat.wrapped_robot_factory(script, watch):
        try:
            run_native("record", args)
        except PortLostError as err:
            error = err
    assert emu.stats.port_losses == 1
    return np.stack(seen), robots[0], root, error


def assert_unbroken_episodes(root: Path, log: np.ndarray, n: int) -> None:
    """The dataset loads with ``n`` episodes, each a whole, unbroken run of the observations
    that does not span the loss."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/rec", root=root)
    assert ds.meta.total_episodes == n
    episodes = np.asarray(ds.hf_dataset["episode_index"])
    state = np.stack([np.asarray(x) for x in ds.hf_dataset["observation.state"]])
    for ep in range(n):
        rows = state[episodes == ep]
        assert len(rows) >= FPS * EPISODE_S  # whole (the virtual clock: 31 frames)
        starts = [i for i in range(len(log) - len(rows) + 1) if (log[i] == rows[0]).all()]
        run = [i for i in starts if (log[i : i + len(rows)] == rows).all()]
        assert run, f"episode {ep} is not one unbroken run of the observations"
        assert not run[0] <= LOSS_AT_OBSERVATION < run[0] + len(rows), f"episode {ep} spans it"


def test_a_recording_across_a_port_reset_rerecords_the_cut_episode_and_loads(
    emulator_factory, tmp_path
):
    """The port resets mid-episode 1: the session goes on, episode 1 is recorded again from its
    start, and the dataset loads with exactly the episodes it saved."""
    pytest.importorskip("lerobot.datasets")
    log, robot, root, error = record_across_a_loss(emulator_factory, tmp_path, OUTAGE_S, PATIENT_S)
    assert error is None
    assert [loss.discarded_episode for loss in robot.keeper.losses] == [True]
    assert_unbroken_episodes(root, log, EPISODES)


def test_a_recording_whose_port_never_comes_back_ends_named_and_keeps_what_it_saved(
    emulator_factory, tmp_path
):
    pytest.importorskip("lerobot.datasets")
    start = time.monotonic()
    gone = float("inf")
    log, robot, root, error = record_across_a_loss(emulator_factory, tmp_path, gone, RECONNECT_S)
    assert isinstance(error, PortGoneError) and "did not come back within 2 s" in str(error)
    assert time.monotonic() - start < 30
    assert_unbroken_episodes(root, log, 1)  # episode 0, saved before the loss
