"""User errors of the ``dexhand`` CLI: one line on stderr, exit code 2, no traceback.

Each case runs ``python -m dexhand ...`` in a subprocess with a bad input and checks what a
user sees: exactly one non-empty stderr line, ``dexhand <command>: error: ...``, naming the
problem (the phrase is written here), exit code 2 and no ``Traceback``; with ``--debug`` the
traceback is there as well. Also: the torchcodec loader noise lerobot prints when torchcodec is
installed but cannot load is gone once the CLI has chosen the video backend.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from dexhand.robots.model.hand_config import default_config_path

ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl", "PYTHONWARNINGS": "ignore"}
ENV.pop("DEXHAND_DEBUG", None)


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dexhand", *args],
        cwd=cwd,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """Bad inputs, one file each."""
    d = tmp_path_factory.mktemp("bad")
    raw = yaml.safe_load(default_config_path().read_text())
    raw["limits"]["finger"][0] = [math.nan, 100]
    (d / "nan_hand.yaml").write_text(yaml.safe_dump(raw))
    (d / "broken.yaml").write_text("dh_tables: [unclosed\n  - x: 1\n")  # a multi-line error
    np.save(d / "nan_kp.npy", np.full((50, 21, 3), np.nan))
    (d / "a_file").write_text("not a folder")
    from toy_dataset import make_toy_dataset

    make_toy_dataset(d / "toy", episodes_per_task=1, n_frames=5, tasks=("pinch_index",))
    (d / "not_a_video.mp4").write_text("not a video")
    (d / "no_episodes" / "meta").mkdir(parents=True)  # what a session that saved none left
    (d / "no_episodes" / "meta" / "info.json").write_text('{"total_episodes": 0}')
    (d / "damaged" / "meta").mkdir(parents=True)
    (d / "damaged" / "meta" / "info.json").write_text("{cut short")
    return d


# (arguments with {d} for the inputs folder, the phrase the one line must contain)
CASES = {
    "hand config with a NaN limit": (
        "model export --format mjcf --out {d}/out.xml --config {d}/nan_hand.yaml",
        "{d}/nan_hand.yaml: field 'limits.finger[0]'",
    ),
    "hand config that is not YAML": (
        "analyze workspace --config {d}/broken.yaml --out {d}/ws",
        "{d}/broken.yaml: not valid YAML",
    ),
    "output under a file": (
        "model export --format urdf --out {d}/a_file/hand.urdf",
        "cannot write {d}/a_file/hand.urdf",
    ),
    "analysis option out of range": (
        "analyze workspace --samples 10 --out {d}/ws",
        "--samples must be at least 1000, got 10",
    ),
    "missing keypoints file": (
        "retarget --input {d}/nope.npy --output {d}/q.npy",
        "not found",
    ),
    "all-undetected keypoints": (
        "retarget --input {d}/nan_kp.npy --output {d}/q.npy",
        "no frame has a detected hand",
    ),
    "missing video": ("track --video {d}/nope.mp4 --output {d}/kp.npy", "video file not found"),
    "fault on a servo the bus lacks": (
        "emulate --fault missing --motor 99",
        "motor 99 is not on this bus",
    ),
    "a rate for 'missing'": (
        "emulate --fault missing --motor 3 --fault-rate 0.5",
        "takes no rate",
    ),
    "an option no fault uses": ("emulate --motor 3", "--motor has no effect"),
    "a lerobot option that does not parse": (
        "record --dataset {d}/ds2 --task pinch_index --episodes 1 -- --robot.control_hz=0",
        "DexHandSimConfig using the given arguments: control_hz must be a positive number",
    ),
    "an empty recording": (
        "record --dataset {d}/ds --task pinch_index --episodes 0",
        "--episodes must be at least 1",
    ),
    # issue 10's remaining red-team cases, and the bad inputs tried after them
    "no training steps (was a ZeroDivisionError)": (
        "train --dataset {d}/toy --steps 0",
        "--steps must be at least 1, got 0",
    ),
    "no training steps passed through to lerobot (was a ZeroDivisionError)": (
        "train --dataset {d}/toy -- --steps=0",
        "--steps must be at least 1, got 0",
    ),
    "an empty recording passed through to lerobot (was exit 0 and an empty stub)": (
        "record --dataset {d}/ds8 --task pinch_index -- --dataset.num_episodes=0",
        "--episodes must be at least 1 (got 0)",
    ),
    "--no-resume on an existing dataset (was lerobot's bare 'File exists')": (
        "record --dataset {d}/toy --task pinch_index --no-resume",
        "the dataset {d}/toy exists and --no-resume was given: leave out --no-resume",
    ),
    "training on a dataset with no episode (was a traceback: a hub lookup)": (
        "train --dataset {d}/no_episodes --steps 5",
        "the dataset at {d}/no_episodes holds no episode",
    ),
    "training output under a file (was found at the first checkpoint)": (
        "train --dataset {d}/toy --steps 5 --output {d}/a_file/run",
        "--output {d}/a_file/run: cannot create its folder",
    ),
    "an empty batch": ("train --dataset {d}/toy --batch-size 0", "--batch-size must be at least 1"),
    "negative torch threads (was a RuntimeError)": (
        "train --dataset {d}/toy --threads -1",
        "--threads must be at least 1, got -1",
    ),
    "an episode of no time": (
        "record --dataset {d}/ds3 --task pinch_index --episode-s 0",
        "--episode-s must be greater than 0, got 0",
    ),
    "a recording at 0 fps": (
        "record --dataset {d}/ds4 --task pinch_index --fps 0",
        "--fps must be at least 1, got 0",
    ),
    "a negative reset time (was accepted)": (
        "record --dataset {d}/ds5 --task pinch_index --reset-s -1 --episodes 1 --episode-s 0.1",
        "--reset-s must be at least 0, got -1",
    ),
    "the real hand without a port (was exit 1, draccus's words)": (
        "record --dataset {d}/ds6 --task pinch_index --preset real",
        "--preset real records on the real hand: give its serial port with --port",
    ),
    "a video source that is not a video (was a traceback)": (
        "record --dataset {d}/ds7 --task pinch_index --source video:{d}/not_a_video.mp4",
        "cannot open {d}/not_a_video.mp4 as a video",
    ),
    "teleop of the real hand without a port": (
        "teleop --robot dexhand",
        "--robot dexhand needs --port",
    ),
    "teleop at 0 fps (was a ZeroDivisionError)": ("teleop --fps 0", "--fps must be at least 1"),
    "a negative duration (was exit 0, nothing run)": (
        "teleop --duration -1",
        "--duration must be greater than 0, got -1",
    ),
    "an unknown eval task": (
        "eval --policy {d}/toy --tasks pinch_index,pinch_foo",
        "--tasks: unknown task(s) ['pinch_foo']; the tasks are ['pinch_index',",
    ),
    "no envs per batch (was clamped silently)": (
        "eval --policy {d}/toy --batch-size 0",
        "--batch-size must be at least 1, got 0",
    ),
    "an unknown servo model (was a KeyError)": (
        "emulate --protocol feetech-scs --model nope",
        "--model 'nope': not a feetech-scs servo; choose from ['scs0009']",
    ),
    "a calibration folder that is a file (was 'File exists')": (
        "emulate --calibration-dir {d}/a_file --id x",
        "--calibration-dir {d}/a_file is not a folder",
    ),
    "retarget output that np.save renames (was exit 0, another file written)": (
        "retarget --input {d}/nan_kp.npy --output {d}/q.txt",
        "--output must end in .npy, got {d}/q.txt",
    ),
}


# lerobot-backed commands that get as far as lerobot (which logs on stderr as its normal output):
# the error is the last line, and no torchcodec noise.
LEROBOT_CASES = {  # opening the dataset probes the video backend
    "an episode the dataset lacks": (
        "replay --dataset {d}/toy --episode 99",
        "dexhand replay: error: no episode 99 in {d}/toy: it has 1 episode (--episode 0)",
    ),
    "a damaged dataset to resume (DatasetDamaged: was a traceback)": (
        "record --dataset {d}/damaged --task pinch_index",
        "dexhand record: error: {d}/damaged/meta/info.json: unreadable",
    ),
    "a webcam that does not open (left an empty dataset stub)": (
        "record --dataset {d}/ds9 --task pinch_index --source webcam:9",
        "dexhand record: error: Failed to open OpenCVCamera(9)",
    ),
    "a misspelt lerobot option after -- (was lerobot-train's 810-line usage)": (
        "train --dataset {d}/toy --steps 5 --output {d}/typo -- --polcy.hidden_dim=8",
        "lerobot-train: error: unrecognized arguments: --polcy.hidden_dim=8",
    ),
    "a report path under a file (was 'File exists' after the replay)": (
        "replay --dataset {d}/toy --report {d}/a_file/r.json",
        "dexhand replay: error: --report {d}/a_file/r.json: {d}/a_file is a file, not a folder",
    ),
}


@pytest.fixture(scope="module")
def results(inputs) -> dict[str, subprocess.CompletedProcess]:
    """Every case's process, run side by side (each spends most of its time importing)."""
    procs = {}
    for case, (args, _) in {**CASES, **LEROBOT_CASES}.items():
        cmd = [sys.executable, "-m", "dexhand", *args.format(d=inputs).split()]
        procs[case] = subprocess.Popen(
            cmd, cwd=inputs, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
    out = {}
    for case, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=300)
        out[case] = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_user_error_is_one_line_and_exit_2(case, inputs, results):
    args, phrase = (text.format(d=inputs) for text in CASES[case])
    proc = results[case]
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert len(lines) == 1, proc.stderr[-2000:]
    command = args.split()[0]
    assert lines[0].startswith(f"dexhand {command}: error: "), lines[0]
    assert phrase in lines[0], lines[0]


@pytest.mark.parametrize("case", list(LEROBOT_CASES))
def test_lerobot_command_error_is_its_last_line_without_torchcodec_noise(case, inputs, results):
    line = LEROBOT_CASES[case][1].format(d=inputs)
    proc = results[case]
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert proc.stderr.strip().splitlines()[-1].startswith(line)
    assert "torchcodec" not in proc.stderr.lower(), proc.stderr[-3000:]
    if "misspelt" in case:  # one usage line, not lerobot-train's 810-line option list
        assert len(proc.stderr.splitlines()) <= 5, proc.stderr[-3000:]


def test_a_session_that_saved_no_episode_leaves_no_dataset(inputs, results):
    """The failed webcam session created its dataset folder and saved nothing: the stub is gone
    (the next run starts afresh), and says so; a dataset that existed before is kept."""
    proc = results["a webcam that does not open (left an empty dataset stub)"]
    assert not (inputs / "ds9").exists()
    assert f"removed the empty dataset stub {inputs / 'ds9'}" in proc.stderr
    assert (inputs / "toy" / "meta" / "info.json").is_file()  # the --no-resume case's


def test_debug_shows_the_traceback(inputs):
    args, phrase = (text.format(d=inputs) for text in CASES["hand config with a NaN limit"])
    proc = run_cli("--debug", *args.split(), cwd=inputs)
    assert proc.returncode == 2
    assert "Traceback (most recent call last)" in proc.stderr
    assert "HandConfigError" in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("dexhand model: error: ")
    assert phrase in proc.stderr.strip().splitlines()[-1]


PROBE = """
import io, logging, sys
log = io.StringIO()
logging.basicConfig(stream=log, level=logging.INFO)
from lerobot.configs.default import DatasetConfig
plain = DatasetConfig(repo_id="local/x").video_backend  # lerobot alone
noisy = "torchcodec" in log.getvalue().lower()
log.seek(0)
log.truncate()
from dexhand.lerobot_ext.cli import choose_video_backend
chosen = choose_video_backend()
after = DatasetConfig(repo_id="local/x").video_backend
import importlib.util
retried = importlib.util.find_spec("torchcodec") is not None and chosen == "pyav"
print(plain, noisy, chosen, after, "torchcodec" in log.getvalue().lower(), retried)
"""


def test_no_torchcodec_noise_once_the_backend_is_chosen(tmp_path):
    """lerobot makes a DatasetConfig (its default video backend probes torchcodec), as the
    record and train scripts do: after the CLI's choice nothing about torchcodec is logged and
    the backend is the one chosen; where torchcodec cannot load, lerobot alone logs its loader
    error (the noise of issue 10)."""
    proc = subprocess.run(
        [sys.executable, "-c", PROBE],
        cwd=tmp_path,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    plain, noisy, chosen, after, noisy_after, retried = proc.stdout.split()
    assert chosen in ("torchcodec", "pyav") and after == chosen
    assert noisy_after == "False" and "torchcodec" not in proc.stderr.lower()
    assert retried == "False"  # decided once: lerobot's probe does not try the loader again
    if chosen == "pyav":  # torchcodec cannot load here
        assert plain == "pyav" and noisy == "True"


def test_servo_and_dataset_faults_are_user_errors_still_caught_as_runtime_errors():
    """A flagged servo and an unrepairable dataset are fixed by the user (one line from the
    CLI), while the code that catches them as ``RuntimeError`` keeps working."""
    from dexhand.dataset.repair import DatasetDamaged
    from dexhand.errors import DexHandUserError
    from dexhand.lerobot_ext.cli import is_user_error
    from dexhand.robots.bus.errors import ServoStatusError

    for err in (ServoStatusError("motor 3 reports overload", 3, ["overload"]), DatasetDamaged("x")):
        assert is_user_error(err) and isinstance(err, DexHandUserError)
        with pytest.raises(RuntimeError):
            raise err


@pytest.mark.parametrize(
    ("value", "minimum", "ok"),
    [(None, 1, True), (1, 1, True), (0, 1, False), (-3, 0, False), (math.nan, 0, False)],
)
def test_require_at_least(value, minimum, ok):
    from dexhand.errors import OptionError, require_at_least

    if ok:
        require_at_least("--n", value, minimum)
    else:
        with pytest.raises(OptionError, match=r"^--n must be at least"):
            require_at_least("--n", value, minimum)


def test_the_config_dump_is_left_out_unless_verbose(caplog, monkeypatch):
    """lerobot's scripts open with their whole config as a pretty-printed dict (25-150 lines):
    dropped inside run_lerobot, kept with --verbose; every other line passes."""
    import logging
    from pprint import pformat

    from dexhand.lerobot_ext.commands.pipeline_common import _no_config_dump

    dump = pformat({f"option_{i}": "x" * 20 for i in range(12)})
    assert "\n" in dump
    monkeypatch.delenv("DEXHAND_VERBOSE", raising=False)
    with caplog.at_level(logging.INFO), _no_config_dump():
        logging.info(dump)
        logging.info("step:1 loss:0.5")
    assert [r.getMessage() for r in caplog.records] == ["step:1 loss:0.5"]
    caplog.clear()
    monkeypatch.setenv("DEXHAND_VERBOSE", "1")
    with caplog.at_level(logging.INFO), _no_config_dump():
        logging.info(dump)
    assert [r.getMessage() for r in caplog.records] == [dump]


def test_ctrl_c_in_training_keeps_a_checkpoint_to_resume_from(inputs, tmp_path):
    """The first Ctrl-C ends the step in progress with lerobot's own checkpoint (``last``
    points to it) and exits 130; before, a run shorter than save_freq kept nothing."""
    import json
    import signal
    import time

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "dexhand", "train", "--dataset", str(inputs / "toy"),
           "--steps", "100000", "--output", str(out), "--", "--log_freq=1"]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)  # fmt: skip
    lines = []
    for line in proc.stdout:  # wait until it trains
        lines.append(line)
        if "step:5 " in line:
            break
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, "".join(lines)[-2000:] + rest[-2000:]
    assert "interrupted: checkpoint saved" in rest
    state = out / "checkpoints" / "last" / "training_state" / "training_step.json"
    step = json.loads(state.read_text())["step"]
    assert 5 <= step < 100000
    assert (out / "checkpoints" / "last" / "pretrained_model" / "config.json").is_file()


def test_choosing_the_backend_without_ffmpeg_imports_no_torch(tmp_path):
    """Without FFmpeg's libraries torchcodec cannot load: the choice is PyAV, made without
    importing torchcodec (whose failing import costs 2-3 s of torch in every lerobot command),
    and lerobot's probe then finds no torchcodec."""
    probe = (
        "import sys, importlib.util\n"
        "from dexhand.lerobot_ext import cli\n"
        "if cli._ffmpeg_present(): print('skip'); sys.exit()\n"
        "print(cli.choose_video_backend(), 'torch' in sys.modules, "
        "importlib.util.find_spec('torchcodec'))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", probe], cwd=tmp_path, env=ENV, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    if proc.stdout.strip() == "skip":
        pytest.skip("FFmpeg's libraries are on this machine")
    assert proc.stdout.split() == ["pyav", "False", "None"]
