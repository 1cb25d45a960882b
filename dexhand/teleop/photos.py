"""Still photos as a hand-pose stream: each photo padded, scaled and held for a few frames.

A photo of a hand is one still frame of a person holding a handshape. Tracked the way a
camera stream is (MediaPipe in video mode, the retargeter warm-started from the previous
frame), each photo is held ``hold`` frames so that the tracker's refinement and the warm start
settle, as a person holding the handshape for a moment would; consecutive photos are other
people's hands, so nothing carries over from one handshape to the next but the tracker's and
the retargeter's state, as when a new person steps in front of the camera.

Small photos whose hands touch the border (the ASL digit photos are 100x100) are padded with
their edge colour by ``pad`` of their size on every side and scaled so the longer side is
``size`` pixels: MediaPipe's palm detector misses hands that fill the frame edge to edge.

- :class:`PhotoFrames`: a :class:`~dexhand.teleop.frames.FrameReader` over photo files.
- :func:`track_photos`: MediaPipe keypoints (n_photos, hold, 21, 3) of a list of photos.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

PAD = 0.4  # of the photo's size, each side
SIZE = 320  # px, the longer side after padding
HOLD = 8  # frames per photo


def prepare_photo(path: str | Path, pad: float = PAD, size: int = SIZE) -> np.ndarray:
    """The photo as RGB uint8, edge-padded by ``pad`` of its size and scaled to ``size`` px."""
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"{path}: not a readable image")
    h, w = bgr.shape[:2]
    py, px = round(pad * h), round(pad * w)
    bgr = cv2.copyMakeBorder(bgr, py, py, px, px, cv2.BORDER_REPLICATE)
    scale = size / max(bgr.shape[:2])
    bgr = cv2.resize(bgr, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


class PhotoFrames:
    """Frames of photo files, each repeated ``hold`` times (a :class:`FrameReader`)."""

    def __init__(
        self, paths: Sequence[str | Path], hold: int = HOLD, pad: float = PAD, size: int = SIZE,
        fps: float = 30.0,
    ) -> None:  # fmt: skip
        if hold < 1:
            raise ValueError(f"hold must be at least 1 frame, got {hold}")
        self.paths = [Path(p) for p in paths]
        self.hold, self.pad, self.size, self.fps = hold, pad, size, fps
        self.frame_count = hold * len(self.paths)
        self._n = 0
        self._image: np.ndarray | None = None

    def open(self) -> None:
        missing = [str(p) for p in self.paths if not p.is_file()]
        if missing:
            raise FileNotFoundError(f"photos not found: {', '.join(missing[:3])}")
        self._n = 0

    def read(self) -> np.ndarray | None:
        if self._n >= self.frame_count:
            return None
        if self._n % self.hold == 0:
            self._image = prepare_photo(self.paths[self._n // self.hold], self.pad, self.size)
        self._n += 1
        return self._image.copy()

    def close(self) -> None:
        self._image = None


def track_photos(
    paths: Sequence[str | Path], hand: str = "right", hold: int = HOLD, model_complexity: int = 1,
    mirrored: bool = False,
) -> np.ndarray:  # fmt: skip
    """MediaPipe world keypoints (len(paths), hold, 21, 3) m of the photos in this order
    (NaN where no hand was found), tracked as one stream (see the module docstring)."""
    from dexhand.teleop.sources import MediaPipeSource

    source = MediaPipeSource(PhotoFrames(paths, hold), hand=hand,
                             model_complexity=model_complexity, mirrored=mirrored)  # fmt: skip
    source.connect()
    frames = []
    try:
        while (pose := source.read()) is not None:
            frames.append(pose.keypoints)
    finally:
        source.close()
    return np.array(frames, dtype=float).reshape(len(paths), hold, 21, 3)
