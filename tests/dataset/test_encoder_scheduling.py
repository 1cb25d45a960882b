"""Encoding a dataset video leaves the recording process's scheduling as it was: SVT-AV1,
lerobot's default codec, raises its caller to SCHED_FIFO 99 where it may (as root)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

ENCODE = """
import os, sys
from pathlib import Path
import numpy as np
from PIL import Image
import lerobot_robot_dexhand  # noqa: F401  (the plugin: installs the recording patches)
from lerobot.datasets import dataset_writer, video_utils

d = Path(sys.argv[1])
(d / "img").mkdir()
for i in range(8):
    Image.fromarray(np.full((32, 32, 3), 20 * i, np.uint8)).save(d / "img" / f"frame-{i:06d}.png")
encode = dataset_writer.encode_video_frames if sys.argv[2] == "patched" else (
    video_utils.encode_video_frames)
before = os.sched_getscheduler(0)
encode(d / "img", d / "out.mp4", 30, overwrite=True)
assert (d / "out.mp4").stat().st_size > 0
print(before, os.sched_getscheduler(0))
"""


def _policies(tmp_path, which: str) -> list[int]:
    out = subprocess.run([sys.executable, "-c", ENCODE, str(tmp_path), which], check=True,
                         capture_output=True, text=True).stdout  # fmt: skip
    return [int(v) for v in out.split()[-2:]]


@pytest.mark.skipif(not hasattr(os, "sched_getscheduler"), reason="Linux scheduling only")
def test_encoding_a_video_keeps_the_scheduling_policy(tmp_path):
    (tmp_path / "a").mkdir()
    assert _policies(tmp_path / "a", "patched") == [os.SCHED_OTHER, os.SCHED_OTHER]
    if os.geteuid() == 0:  # where SVT-AV1 may raise it: lerobot's own call does
        (tmp_path / "b").mkdir()
        assert _policies(tmp_path / "b", "plain") == [os.SCHED_OTHER, os.SCHED_FIFO]
