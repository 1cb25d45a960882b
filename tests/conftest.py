"""Shared fixtures: the packaged hand description and the shared data folder."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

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
    from dexhand.lerobot_ext.commands.track import track_video

    return track_video(hand_video, model_complexity=1, progress=False)
