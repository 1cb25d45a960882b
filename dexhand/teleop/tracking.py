"""Tracking a recorded video: MediaPipe keypoints of every frame, and the keypoints file.

- :func:`track_video`: keypoints (T, 21, 3) m and the metadata of a video file (the ``dexhand
  track`` command and the design optimiser call it).
- :func:`write_keypoints`: ``KP.npy`` and its ``KP.npy.json`` sidecar, atomically.
- :func:`check_video` / :func:`check_video_source`: a clear error for a file that is missing
  or cannot be opened as a video, before any work starts.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from dexhand.errors import DexHandUserError


def track_video(
    video: Path,
    hand: str = "right",
    model_complexity: int = 1,
    mirrored: bool = False,
    max_frames: int | None = None,
    progress: bool = True,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Run MediaPipe over a video; returns keypoints (T, 21, 3) and the metadata dict."""
    from tqdm import tqdm

    from dexhand.teleop.frames import VideoFileFrames
    from dexhand.teleop.sources import MediaPipeSource

    frames = VideoFileFrames(video)
    source = MediaPipeSource(frames, hand=hand, model_complexity=model_complexity,
                             mirrored=mirrored)  # fmt: skip
    kps: list[np.ndarray] = []
    meta: dict[str, Any] = {
        "video": str(video), "hand": hand, "model_complexity": model_complexity,
        "mirrored": mirrored, "units": "m", "order": "mediapipe",
        "detected": [], "confidence": [], "labels": [], "ms_per_frame": [], "capture_ms": [],
        "timestamps": [],
    }  # fmt: skip
    source.connect()
    total = frames.frame_count if max_frames is None else min(max_frames, frames.frame_count)
    bar = tqdm(total=total or None, unit="frame", disable=not progress, desc="track")
    try:
        while max_frames is None or len(kps) < max_frames:
            pose = source.read()
            if pose is None:
                break
            kps.append(pose.keypoints)
            meta["detected"].append(bool(pose.detected))
            meta["confidence"].append(round(float(pose.confidence), 4))
            meta["labels"].append(source.last_label)
            meta["ms_per_frame"].append(round(pose.timings_ms["tracking"], 3))
            meta["capture_ms"].append(round(pose.timings_ms["capture"], 3))
            meta["timestamps"].append(round(pose.timestamp, 6))
            bar.update(1)
    except KeyboardInterrupt:
        meta["interrupted"] = True
    finally:
        bar.close()
        source.close()
    meta["fps"] = frames.fps
    meta["frames"] = len(kps)
    meta["frames_expected"] = frames.frame_count
    wanted = total if not meta.get("interrupted") else len(kps)
    meta["undecoded_frames"] = max(0, wanted - len(kps))
    meta["detection_rate"] = float(np.mean(meta["detected"])) if kps else 0.0
    meta["median_ms_per_frame"] = float(np.median(meta["ms_per_frame"])) if kps else None
    arr = np.array(kps, dtype=np.float32).reshape(-1, 21, 3)
    return arr, meta


def write_keypoints(output: Path, keypoints: np.ndarray, meta: dict[str, Any]) -> Path:
    """Write ``output`` (.npy) and its ``.npy.json`` sidecar atomically; returns the sidecar."""
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = output.with_name(output.name + ".tmp.npy")
    np.save(tmp, keypoints)
    os.replace(tmp, output)
    side = output.with_name(output.name + ".json")
    side.write_text(json.dumps(meta, indent=1))
    return side


@contextmanager
def _native_stderr_silenced() -> Iterator[None]:
    """File descriptor 2 to /dev/null for the block: FFmpeg (inside OpenCV) logs a bad file on
    it from C, before our one-line error; Python's ``sys.stderr`` is not involved."""
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def check_video(video: Path) -> None:
    """Raise a :class:`DexHandUserError` when ``video`` is missing or cannot be opened."""
    from dexhand.teleop.frames import VideoFileFrames

    if not video.is_file():
        raise DexHandUserError(f"video file not found: {video}")
    probe = VideoFileFrames(video, prefetch=0)
    try:
        with _native_stderr_silenced():  # FFmpeg's own "moov atom not found" line
            probe.open()
    except RuntimeError as err:
        raise DexHandUserError(
            f"cannot open {video} as a video (not a video, or damaged: a file cut short loses "
            "its index); check the file or re-encode it"
        ) from err
    finally:
        probe.close()


def check_video_source(source: str | None) -> None:
    """A ``video:PATH`` hand-pose source (``record``, ``teleop``) must open as a video: checked
    up front, as OpenCV's "cannot open video" would otherwise surface from lerobot's loop."""
    kind, _, path = str(source or "").partition(":")
    if kind.strip().lower() == "video" and path:
        check_video(Path(path))
