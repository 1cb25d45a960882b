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
        "record --dataset {d}/ds2 --task pinch_index --fps 0 --episodes 1",
        "DexHandSimConfig using the given arguments: control_hz must be a positive number",
    ),
    "an empty recording": (
        "record --dataset {d}/ds --task pinch_index --episodes 0",
        "--episodes must be at least 1",
    ),
}


# lerobot-backed commands that get as far as lerobot (which logs on stderr as its normal output):
# the error is the last line, and no torchcodec noise.
LEROBOT_CASES = {  # opening the dataset probes the video backend
    "an episode the dataset lacks": (
        "replay --dataset {d}/toy --episode 99",
        "dexhand replay: error: ",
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
