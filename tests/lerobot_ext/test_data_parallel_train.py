"""Data-parallel lerobot-train through ``accelerate launch`` (LeRobot's own path), on CPU:
two processes (gloo) run the README's command for a few steps; both ranks end with the same
weights, and the loss follows a one-process run at the same global batch."""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from toy_dataset import make_toy_dataset

PROBE = Path(__file__).parent / "dp_probe"  # sitecustomize: each rank saves its weights
STEPS, GLOBAL_BATCH = 40, 16
LOSS = re.compile(r"step:(\d+) .*? loss:([0-9.]+)")
# The per-rank batches are other samples than the one-process batch (each rank draws its own
# shuffled half), so the curves agree in level, not step by step: the mean loss of the last
# ten steps within LOSS_TOLERANCE of each other (measured: 1.7 % apart).
LOSS_TOLERANCE = 0.15


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _train(dataset: Path, out: Path, processes: int, probe: Path, no_sync: bool = False):
    """``dexhand train`` on ``processes`` ranks (batch split evenly); (losses, per-rank weights)."""
    train = ["-m", "dexhand", "train", "--dataset", str(dataset), "--steps", str(STEPS),
             "--batch-size", str(GLOBAL_BATCH // processes), "--output", str(out), "--",
             "--log_freq=1", "--seed=3"]  # fmt: skip
    if processes == 1:
        cmd = [sys.executable, *train]
    else:  # the README's data-parallel command
        accelerate = str(Path(sys.executable).with_name("accelerate"))
        cmd = [accelerate, "launch", "--multi_gpu", f"--num_processes={processes}",
               "--num_machines=1", "--mixed_precision=no", "--dynamo_backend=no",
               f"--main_process_port={_free_port()}", *train]  # fmt: skip
    probe.mkdir()
    path = os.pathsep.join([str(PROBE), os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, PYTHONPATH=path, DEXHAND_DP_PROBE=str(probe), CUDA_VISIBLE_DEVICES="",
               DEXHAND_DP_PROBE_NO_SYNC="1" if no_sync else "0")  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-3000:]
    assert f"Effective batch size: {GLOBAL_BATCH // processes} x {processes}" in log
    losses = {int(s): float(v) for s, v in LOSS.findall(log)}
    weights = [torch.load(p) for p in sorted(probe.glob("rank*_model0.pt"))]
    assert len(weights) == processes
    return np.array([losses[s] for s in range(1, STEPS + 1)]), weights


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.skipif(shutil.which("accelerate", path=str(Path(sys.executable).parent)) is None,
                    reason="accelerate is not installed beside this Python")  # fmt: skip
def test_two_cpu_processes_train_one_policy_as_one_process_does(tmp_path):
    dataset = tmp_path / "toy"
    make_toy_dataset(dataset, episodes_per_task=2, n_frames=30)
    one, (w_one,) = _train(dataset, tmp_path / "one", 1, tmp_path / "probe_one")
    two, (rank0, rank1) = _train(dataset, tmp_path / "two", 2, tmp_path / "probe_two")

    assert _same(rank0, rank1)  # the gradients were all-reduced at every step
    assert not _same(rank0, w_one)  # other samples: another (equally trained) policy
    tail_one, tail_two = one[-10:].mean(), two[-10:].mean()
    assert abs(tail_two - tail_one) <= LOSS_TOLERANCE * tail_one, (one, two)
    assert tail_two < 0.8 * two[:3].mean()  # and it learned

    # The negative control: without the all-reduce the ranks drift apart.
    _, (drift0, drift1) = _train(dataset, tmp_path / "nosync", 2, tmp_path / "probe_nosync", True)
    assert not _same(drift0, drift1)
