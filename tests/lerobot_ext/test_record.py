"""Record and replay: lerobot-record / -replay / -teleoperate with dexhand_sim + dexhand_gesture."""

from __future__ import annotations

import os
import selectors
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pipeline_fixtures
import pytest
from pipeline_fixtures import (
    dexhand_record_args,
    record_args,
    replay_on_sim,
    require_lerobot_datasets,
    run_native,
)

require_lerobot_datasets()

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

from dexhand.errors import OptionError  # noqa: E402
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


# Ctrl-C through `dexhand record`: episodes of EPISODE_S_VC s at FPS on lerobot-record's loop run
# on a virtual clock (tests/pipeline_fixtures.py), so an episode holds exactly
# ceil(EPISODE_S_VC * FPS) frames; 1.05 s keeps the end half a frame away from a tick.
EPISODE_S_VC = 1.05
FRAMES_PER_EPISODE = 32  # ceil(1.05 * 30)
KEPT = 2  # episodes saved before the Ctrl-C
EXIT_ON_CTRL_C = 130  # dexhand's documented exit status on KeyboardInterrupt (128 + SIGINT)


def _dexhand_record(root: Path, episodes: int, seed: int) -> list[str]:
    return dexhand_record_args(root, episodes, EPISODE_S_VC, FPS, seed)


def _columns(ds: LeRobotDataset) -> dict[str, np.ndarray]:
    return {
        k: np.stack([np.asarray(v) for v in ds.hf_dataset[k]])
        for k in ("episode_index", "frame_index", "observation.state", "action")
    }


def test_ctrl_c_in_dexhand_record_keeps_the_saved_episodes_exactly(tmp_path):
    """SIGINT 5 frames into episode 2 of `dexhand record`: episodes 0-1 kept, exactly as recorded.

    The subprocess stops at a deterministic frame (the virtual clock's pause), the test sends
    SIGINT there; the kept episodes must equal an uninterrupted run of the same seed, bit for
    bit, and a different seed must give different data (so the equality is not vacuous).
    """
    root = tmp_path / "interrupted"
    env = dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
    fixtures = Path(__file__).resolve().parents[1] / "pipeline_fixtures.py"
    pause = KEPT * FRAMES_PER_EPISODE + 5
    cmd = [sys.executable, str(fixtures), str(FPS), str(pause), *_dexhand_record(root, 5, 7)]
    log = tmp_path / "stderr.log"
    with log.open("wb") as err:
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=err)
    out = b""
    try:
        with selectors.DefaultSelector() as sel:  # never blocks past the deadline
            sel.register(proc.stdout, selectors.EVENT_READ)
            deadline = time.monotonic() + 180
            while pipeline_fixtures.PAUSED.encode() not in out:
                left = deadline - time.monotonic()
                assert left > 0, f"no pause within 180 s; stderr: {log.read_text()[-2000:]}"
                if sel.select(timeout=min(left, 1.0)):
                    chunk = os.read(proc.stdout.fileno(), 4096)
                    assert chunk, f"exited before the pause; stderr: {log.read_text()[-2000:]}"
                    out += chunk
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=120)
        out += proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
    assert rc == EXIT_ON_CTRL_C, log.read_text()[-2000:]
    assert b"dataset:" not in out  # the wrapper did not report a normal end
    assert "interrupted" in log.read_text().splitlines()[-1]

    ds = _load(root)
    assert ds.num_episodes == KEPT  # the episode in progress is dropped
    assert list(ds.meta.episodes["length"]) == [FRAMES_PER_EPISODE] * KEPT
    got = _columns(ds)
    np.testing.assert_array_equal(got["episode_index"], np.repeat(np.arange(KEPT), 32))
    np.testing.assert_array_equal(got["frame_index"], np.tile(np.arange(32), KEPT))

    ref_root = tmp_path / "uninterrupted"
    assert pipeline_fixtures.dexhand_on_virtual_clock(_dexhand_record(ref_root, KEPT, 7), FPS) == 0
    ref = _columns(_load(ref_root))
    for key in ("observation.state", "action"):
        np.testing.assert_array_equal(got[key], ref[key], err_msg=key)
    assert np.ptp(got["action"], axis=0).max() > 5.0  # the hand moved: not a trivial equality

    other_root = tmp_path / "other_seed"
    assert pipeline_fixtures.dexhand_on_virtual_clock(_dexhand_record(other_root, 1, 8), FPS) == 0
    other = _columns(_load(other_root))["action"]
    assert np.abs(other - ref["action"][:FRAMES_PER_EPISODE]).max() > 1.0  # another human


def test_lerobot_replay_reproduces_the_episode_on_dexhand_sim(recorded, tmp_path):
    """lerobot-replay itself, observed: the sim is deterministic, so the joints match."""
    result = replay_cmd.replay(recorded, episode=0, report=tmp_path / "replay.json")
    ds = LeRobotDataset(f"local/{recorded.name}", root=recorded, episodes=[0])
    assert result["command_error"]["frames"] == ds.num_frames - 1
    assert result["state_error"]["frames"] == ds.num_frames
    assert result["state_error"]["max_deg"] < 1e-3  # same start, same actions, same physics
    assert 0.0 < result["command_error"]["mean_deg"] < 10.0
    assert (tmp_path / "replay.json").is_file()


SIM_STEP_DEG = 20.0  # dexhand_sim's documented per-tick step limit (max_relative_target)
EXACT_DEG = 1e-6  # sent == the rule applied to float32 data read back as float64: measured 0.0


def test_native_lerobot_replay_sends_every_recorded_action_through_the_safety_rule(
    recorded, hand_config
):
    """lerobot-replay on dexhand_sim, every frame: what reaches the sim is the dataset's action,
    clamped to present +- 20 deg and then to the joint limits (the rule, written out here)."""
    probe = replay_on_sim(recorded, 1)
    names = [f"{n}.pos" for n in hand_config.joint_names]
    actions = _episode_actions(_load(recorded), 1).astype(float)
    sent = np.array([[a[k] for k in names] for a in probe.sent])
    present = np.array([[o[k] for k in names] for o in probe.observed])
    assert sent.shape == present.shape == actions.shape  # one observation and one send per frame
    lo, hi = np.degrees(hand_config.lower), np.degrees(hand_config.upper)
    expected = np.clip(np.clip(actions, present - SIM_STEP_DEG, present + SIM_STEP_DEG), lo, hi)
    np.testing.assert_allclose(sent, expected, rtol=0, atol=EXACT_DEG)
    # the rule matters here: episode 1 starts from the open hand, not where it was recorded
    assert (np.abs(sent - actions) > 1.0).any(axis=1).sum() >= 5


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
    text = "wave at the camera"
    args, _ = record_cmd.record_args("mine", text, extra=["--teleop.source=webcam:1"])
    assert "--resume=true" in args  # an existing dataset is appended to
    assert f"--dataset.single_task={text}" in args and "--teleop.source=webcam:1" in args
    # a misspelt task name is not recorded as free text
    with pytest.raises(OptionError, match="did you mean pinch_index"):
        record_cmd.record_args("mine", "pinch_indx")
    with pytest.raises(OptionError, match="more than one word"):
        record_cmd.record_args("mine", "wave")
    with pytest.raises(SystemExit, match="no record preset"):
        record_cmd.record_args("mine", "pinch_index", preset="moon")


def test_dexhand_record_refuses_an_empty_recording(tmp_path):
    """--episodes 0 used to leave an empty stub dataset; now nothing is created."""
    for bad in (0, -2):
        with pytest.raises(SystemExit, match=f"--episodes must be at least 1 \\(got {bad}\\)"):
            record_cmd.record(tmp_path / "empty", "pinch_index", episodes=bad)
    assert not (tmp_path / "empty").exists()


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


# dexhand over a fresh emulator vs the dexhand_sim recording (measured on 3 runs: state error
# mean 1.9-2.0 deg, max 14.5-14.7 deg, the thumb held where the sim's fingertips block each
# other; command error mean 1.1-1.3 deg). A slower loop only lets the servos settle more.
EMU_STATE_MEAN_DEG = 3.0
EMU_STATE_MAX_DEG = 20.0
EMU_COMMAND_MEAN_DEG = 2.0
ENCODER_TICK_DEG = 360 / 4096  # both hands start open: equal up to one encoder tick


def test_replay_on_the_real_robot_type_over_the_emulator(
    recorded, emulated_port, tmp_path, monkeypatch
):
    port, cal_dir = emulated_port
    probe = replay_cmd.TrackingProbe()
    monkeypatch.setattr(replay_cmd, "TrackingProbe", lambda: probe)  # observe what it observes
    result = replay_cmd.replay(
        recorded,
        episode=0,
        robot="dexhand",
        port=port,
        report=tmp_path / "replay_emu.json",
        extra=["--robot.id=emu", f"--robot.calibration_dir={cal_dir}"],
    )
    ds = LeRobotDataset(f"local/{recorded.name}", root=recorded, episodes=[0])
    state = np.stack([np.asarray(x) for x in ds.hf_dataset["observation.state"]]).astype(float)
    names = list(ds.features["observation.state"]["names"])
    seen = np.array([[o[k] for k in names] for o in probe.observed])
    assert seen.shape == state.shape
    np.testing.assert_allclose(seen[0], state[0], rtol=0, atol=ENCODER_TICK_DEG)
    err = np.abs(seen - state)
    assert err.mean() < EMU_STATE_MEAN_DEG and err.max() < EMU_STATE_MAX_DEG
    assert result["state_error"]["frames"] == ds.num_frames
    assert result["state_error"]["mean_deg"] == pytest.approx(err.mean())  # the report agrees
    assert result["command_error"]["frames"] == ds.num_frames - 1
    # the emulated servos reach each goal by the next read, up to the robot's 10 deg step limit
    assert result["command_error"]["mean_deg"] < EMU_COMMAND_MEAN_DEG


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
