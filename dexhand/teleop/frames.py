"""Frame readers: RGB frames from a video file or a LeRobot camera (OpenCV webcam, RealSense).

Any object with ``fps`` and ``open``/``read``/``close`` (the :class:`FrameReader` protocol)
can feed :class:`~dexhand.teleop.sources.MediaPipeSource`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from dexhand.teleop.streaming import Producer, pace


class FrameReader(Protocol):
    """RGB frames (H, W, 3) uint8; ``read`` returns None at the end of the stream."""

    fps: float

    def open(self) -> None: ...

    def read(self) -> np.ndarray | None: ...

    def close(self) -> None: ...


class VideoFileFrames:
    """Frames of a video file through OpenCV, decoded ahead in a thread (``prefetch``).

    ``realtime`` paces frames at the file's frame rate, like a live camera would.
    """

    def __init__(self, path: str | Path, realtime: bool = False, prefetch: int = 4) -> None:
        self.path = Path(path)
        self.realtime = realtime
        self.prefetch = prefetch
        self.fps = 30.0
        self.frame_count = 0
        self._cap: Any = None
        self._producer: Producer | None = None
        self._n = 0
        self._t0 = 0.0

    def open(self) -> None:
        import cv2

        if not self.path.is_file():
            raise FileNotFoundError(f"video file not found: {self.path}")
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise RuntimeError(f"OpenCV cannot open video {self.path}")
        self.fps = float(self._cap.get(cv2.CAP_PROP_FPS)) or 30.0
        self.frame_count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self._n, self._t0 = 0, time.monotonic()
        if self.prefetch > 0:
            self._producer = Producer(self._decode_one, self.prefetch)

    def _decode_one(self) -> np.ndarray | None:
        import cv2

        ok, bgr = self._cap.read()
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) if ok else None

    def read(self) -> np.ndarray | None:
        if self._cap is None:
            raise RuntimeError("VideoFileFrames.read() before open()")
        frame = self._producer.get() if self._producer is not None else self._decode_one()
        if frame is None:
            return None
        if self.realtime:
            pace(self._t0, self._n, self.fps)
        self._n += 1
        return frame

    def close(self) -> None:
        if self._producer is not None:
            self._producer.stop(timeout=2.0)
            self._producer = None
        if self._cap is not None:
            self._cap.release()
            self._cap = None


class _LeRobotCameraFrames:
    """Frames from a connected LeRobot camera (``self.camera``), RGB."""

    camera: Any
    fps: float

    def open(self) -> None:
        self.camera.connect()
        self.fps = float(self.camera.fps or self.fps)

    def read(self) -> np.ndarray | None:
        return self.camera.read()

    def close(self) -> None:
        if self.camera.is_connected:
            self.camera.disconnect()


class OpenCVCameraFrames(_LeRobotCameraFrames):
    """A webcam through LeRobot's ``OpenCVCamera`` (RGB)."""

    def __init__(
        self,
        index: int | Path = 0,
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
    ) -> None:
        from lerobot.cameras.opencv import OpenCVCamera, OpenCVCameraConfig

        # A video file has no exposure to settle, and lerobot's unpaced read thread reaches
        # the end of a short file during the default 1 s warm-up (and then stops).
        warmup_s = 0 if isinstance(index, Path) or not str(index).isdigit() else 1
        cfg = OpenCVCameraConfig(
            index_or_path=index, width=width, height=height, fps=fps, warmup_s=warmup_s
        )
        self.camera = OpenCVCamera(cfg)
        self.fps = float(fps or 30.0)


class RealSenseFrames(_LeRobotCameraFrames):
    """The RGB stream of an Intel RealSense (the paper's D455) through LeRobot."""

    def __init__(
        self,
        serial_or_name: str,
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
    ) -> None:
        from lerobot.utils.import_utils import _pyrealsense2_available

        if not _pyrealsense2_available:
            raise RuntimeError("the realsense source needs pyrealsense2 (pip install pyrealsense2)")
        from lerobot.cameras.realsense import RealSenseCamera, RealSenseCameraConfig

        if not serial_or_name:  # the first camera found
            found = RealSenseCamera.find_cameras()
            if not found:
                raise RuntimeError("no RealSense camera found")
            serial_or_name = str(found[0]["id"])
        cfg = RealSenseCameraConfig(
            serial_number_or_name=serial_or_name, width=width, height=height, fps=fps
        )
        self.camera = RealSenseCamera(cfg)
        self.fps = float(fps or 30.0)
