"""Record and replay: lerobot-record / -replay / -teleoperate with dexhand_sim + dexhand_gesture."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pipeline_fixtures import record_args, require_lerobot_datasets, run_native

require_lerobot_datasets()

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

from dexhand.lerobot_ext.commands import record as record_cmd  # noqa: E402
from dexhand.lerobot_ext.commands import replay as replay_cmd  # noqa: E402

FPS = 30
EPISODE_S = 1.0


def _load(root: Path) -> LeRobotDataset:
    return LeRobotDataset(f"local/{root.name}", root=root)


def _episode_actions(ds: LeRobotDataset, episode: int) -> np.ndarray:
    ep = np.asarray(ds.hf_dataset["episode_index"])
    act = np.stack([np.asarray(a) for a in ds.hf_dataset["action"]])
    return act[ep == episode]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """Two 1 s episodes of the synthetic human driving dexhand_sim, by lerobot-record."""
    root = tmp_path_factory.mktemp("rec") / "sim_rec"
    run_native("record", record_args(root, "pinch_index", episodes=2, seconds=EPISODE_S))
    return root


def test_recorded_dataset_has_the_features_and_lengths(recorded, hand_config):
    ds = _load(recorded)
    names = [f"{n}.pos" for n in hand_config.joint_names]
    for key in ("observation.state", "action"):
        assert ds.features[key]["shape"] == (16,)
        assert ds.features[key]["names"] == names
    assert ds.meta.robot_type == "dexhand_sim"
    assert ds.fps == FPS
    assert ds.num_episodes == 2
    lengths = list(ds.meta.episodes["length"])
    assert sum(lengths) == ds.num_frames
    # 1 s at 30 fps; a loop slowed by a busy machine records fewer frames, never more
    assert all(10 <= n <= FPS * EPISODE_S + 1 for n in lengths)
    assert list(ds.meta.tasks.index) == ["pinch_index"]
    act = np.stack([np.asarray(a) for a in ds.hf_dataset["action"]])
    lo, hi = np.degrees(hand_config.lower), np.degrees(hand_config.upper)
    assert np.all(act >= lo - 1e-3) and np.all(act <= hi + 1e-3)
    assert np.ptp(act, axis=0).max() > 5.0  # the teleoperated hand moved


def test_resume_appends_and_keeps_the_saved_episodes(recorded, tmp_path):
    root = tmp_path / recorded.name
    shutil.copytree(recorded, root)
    before = _load(root)
    first = [_episode_actions(before, e) for e in range(2)]
    run_native("record", record_args(root, "pinch_middle", episodes=1, seconds=0.5, resume="true"))
    after = _load(root)
    assert after.num_episodes == 3
    assert sorted(after.meta.tasks.index) == ["pinch_index", "pinch_middle"]
    for e in range(2):
        np.testing.assert_array_equal(_episode_actions(after, e), first[e])


def test_ctrl_c_keeps_every_saved_episode(tmp_path):
    """SIGINT in the middle of an episode: lerobot finalises what was saved."""
    root = tmp_path / "interrupted"
    env = dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "lerobot.scripts.lerobot_record"]
    cmd += record_args(root, "pinch_ring", episodes=50, seconds=0.5)
    proc = subprocess.Popen(
        cmd, env=env, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True
    )
    deadline = time.monotonic() + 240
    try:
        for line in proc.stderr:  # lerobot logs "Recording episode N" as each one starts
            if "Recording episode 2" in line or time.monotonic() > deadline:
                break
        time.sleep(0.2)  # inside episode 2
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    ds = _load(root)
    assert ds.num_episodes == 2  # episodes 0 and 1; the one interrupted is dropped
    assert sum(ds.meta.episodes["length"]) == ds.num_frames == len(ds.hf_dataset)
    assert np.isfinite(np.stack([np.asarray(a) for a in ds.hf_dataset["action"]])).all()


def test_lerobot_replay_reproduces_the_episode_on_dexhand_sim(recorded, tmp_path):
    """lerobot-replay itself, observed: the sim is deterministic, so the joints match."""
    result = replay_cmd.replay(recorded, episode=0, report=tmp_path / "replay.json")
    ds = LeRobotDataset(f"local/{recorded.name}", root=recorded, episodes=[0])
    assert result["command_error"]["frames"] == ds.num_frames - 1
    assert result["state_error"]["frames"] == ds.num_frames
    assert result["state_error"]["max_deg"] < 1e-3  # same start, same actions, same physics
    assert 0.0 < result["command_error"]["mean_deg"] < 10.0
    assert (tmp_path / "replay.json").is_file()


def test_native_lerobot_replay_accepts_dexhand_sim(recorded):
    probe = replay_cmd.TrackingProbe()
    import lerobot.scripts.lerobot_replay as replay_script

    with replay_cmd.probed(probe, replay_script):
        run_native(
            "replay",
            [
                "--robot.type=dexhand_sim",
                f"--dataset.repo_id=local/{recorded.name}",
                f"--dataset.root={recorded}",
                "--dataset.episode=1",
                "--play_sounds=false",
            ],
        )
    ds = LeRobotDataset(f"local/{recorded.name}", root=recorded, episodes=[1])
    assert len(probe.sent) == ds.num_frames
    np.testing.assert_allclose(
        [list(a.values()) for a in probe.sent][-1],
        _episode_actions(_load(recorded), 1)[-1],
        atol=20.0,  # the sim limits each tick's change to max_relative_target (20 deg)
    )


def test_lerobot_teleoperate_drives_dexhand_sim():
    import lerobot.scripts.lerobot_teleoperate as script

    probe = replay_cmd.TrackingProbe()
    with replay_cmd.probed(probe, script):
        run_native(
            "teleoperate",
            [
                "--robot.type=dexhand_sim",
                "--teleop.type=dexhand_gesture",
                "--teleop.source=synthetic",
                "--fps=30",
                "--teleop_time_s=1.0",
            ],
        )
    assert 10 <= len(probe.sent) <= 31
    sent = np.array([list(a.values()) for a in probe.sent])
    assert np.ptp(sent, axis=0).max() > 5.0


def test_dexhand_record_defaults(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args, root = record_cmd.record_args("mine", "pinch_index", episodes=3, fps=15)
    assert root == Path("datasets/mine")
    assert "--dataset.root=datasets/mine" in args and "--dataset.push_to_hub=false" in args
    assert "--resume=false" in args and "--dataset.num_episodes=3" in args
    assert "--robot.control_hz=15" in args  # one sim tick per recorded frame
    assert any(a.startswith("--dataset.single_task=Pinch the index") for a in args)
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text("{}")
    args, _ = record_cmd.record_args("mine", "wave", extra=["--teleop.source=webcam:1"])
    assert "--resume=true" in args  # an existing dataset is appended to
    assert "--dataset.single_task=wave" in args and "--teleop.source=webcam:1" in args
    with pytest.raises(SystemExit, match="no record preset"):
        record_cmd.record_args("mine", "pinch_index", preset="moon")


@pytest.fixture
def emulated_port(tmp_path):
    """`dexhand emulate` in a subprocess: 16 emulated STS servos on a pty, calibration written."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [
        sys.executable,
        "-m",
        "dexhand.lerobot_ext.cli",
        "emulate",
        "--calibration-dir",
        str(tmp_path),
    ]
    proc = subprocess.Popen(
        [*cmd, "--id", "emu"], env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    try:
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/"), f"dexhand emulate printed {port!r}"
        yield port, tmp_path
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()


def test_replay_on_the_real_robot_type_over_the_emulator(recorded, emulated_port, tmp_path):
    port, cal_dir = emulated_port
    result = replay_cmd.replay(
        recorded,
        episode=0,
        robot="dexhand",
        port=port,
        report=tmp_path / "replay_emu.json",
        extra=["--robot.id=emu", f"--robot.calibration_dir={cal_dir}"],
    )
    ds = LeRobotDataset(f"local/{recorded.name}", root=recorded, episodes=[0])
    assert result["command_error"]["frames"] == ds.num_frames - 1
    # the emulated servos reach each goal by the next read, up to the robot's 10 deg step limit
    assert result["command_error"]["mean_deg"] < 10.0
    assert result["state_error"]["frames"] == ds.num_frames


def test_lerobot_calibrate_applies_a_calibration_file_over_the_emulator(emulated_port, tmp_path):
    import json

    port, cal_dir = emulated_port
    saved = tmp_path / "saved"
    run_native(
        "calibrate",
        [
            "--robot.type=dexhand",
            f"--robot.port={port}",
            "--robot.id=fresh",
            f"--robot.calibration_dir={saved}",
            f"--robot.calibration_file={cal_dir / 'emu.json'}",
        ],
    )
    written = json.loads((saved / "fresh.json").read_text())
    assert written == json.loads((cal_dir / "emu.json").read_text())
    assert len(written) == 16
