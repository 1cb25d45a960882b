"""glibc keeps a training step's large freed tensors: no page faults to allocate them again."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

# A step as a training step makes them: four 9.4 MB tensors (a batch of 64 float camera frames
# of 96x128) alive at once, then freed; the minor page faults of 20 such steps after warm-up.
# By default glibc trims the freed top of its heap and faults every page in again next step.
_FAULTS = """
import resource, sys, torch
from dexhand.lerobot_ext import heap
if sys.argv[1] == "keep":
    assert heap.keep_freed_blocks()
frames = torch.zeros(64, 3, 96, 128, dtype=torch.uint8)
def step():
    a = frames.float(); b = a / 255.0; c = b - 0.5; d = c * 2.0
    return float(d[0, 0, 0, 0])
for _ in range(5):
    step()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    step()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""
PAGES = 64 * 3 * 96 * 128 * 4 // 4096  # one float batch: 2304 pages


def _faults(mode: str) -> int:
    run = subprocess.run([sys.executable, "-c", _FAULTS, mode], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return int(run.stdout.split()[-1])


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="a glibc setting")
def test_freed_batches_are_reused_without_page_faults() -> None:
    default, kept = _faults("default"), _faults("keep")
    assert default > 20 * 2 * PAGES  # measured 183680: every step faults its tensors in again
    assert kept < 3 * PAGES  # measured 4608: at most a block or two, once
