"""Shared fixtures: the packaged hand description and the shared data folder."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import dexhand.people  # noqa: E402, F401  (the synthetic and operator sources, as the plugin adds them)

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO_ROOT.parent / "shared" / "data"
HAND_VIDEO = SHARED_DATA / "human_hand_video.mp4"


@pytest.fixture(scope="session")
def hand_config():
    from dexhand.robots.model.hand_config import load_hand_config

    return load_hand_config()


@pytest.fixture(scope="session")
def hand_video() -> Path:
    if not HAND_VIDEO.is_file():
        pytest.skip(f"shared video not found at {HAND_VIDEO} (../shared/data beside the repo)")
    return HAND_VIDEO


@pytest.fixture(scope="session")
def tracked_hand_video(hand_video):
    """``dexhand track``'s keypoints (T, 21, 3) and metadata for the shared video, tracked in
    this session (MediaPipe, about 15 s, once): tests never read a cached keypoints file."""
    from dexhand.teleop.tracking import track_video

    return track_video(hand_video, model_complexity=1, progress=False)


ASL_DEV = SHARED_DATA / "asl_dev"
ASL_PER_DIGIT = 16  # photos of each ASL digit in the tests' fixed subset


@pytest.fixture(scope="session")
def tracked_asl_subset():
    """A fixed subset of the real ASL development photos (``ASL_PER_DIGIT`` per digit, evenly
    spaced by name), shuffled, and their MediaPipe keypoints (n, hold, 21, 3), tracked in this
    session (about 10 s, once; never from the benchmark's cache)."""
    from dexhand.teleop import asl_photos

    if not ASL_DEV.is_dir():
        pytest.skip(f"ASL photos not found at {ASL_DEV} (../shared/data beside the repo)")
    paths, digits = asl_photos.photo_set(ASL_DEV, per_digit=ASL_PER_DIGIT)
    return paths, digits, asl_photos.tracked(paths, cache=None)
