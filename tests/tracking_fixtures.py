"""Helpers shared by the tracking tests: MediaPipe runs once per session (about 15 s)."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np


@functools.lru_cache(maxsize=2)
def tracked_video(video: Path, model_complexity: int = 1) -> tuple[np.ndarray, dict[str, Any]]:
    """``dexhand track``'s keypoints and metadata for a whole video (cached per session)."""
    from dexhand.lerobot_ext.commands.track import track_video

    return track_video(video, model_complexity=model_complexity, progress=False)
