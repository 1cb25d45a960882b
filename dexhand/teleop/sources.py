"""Hand-pose sources: MediaPipe on camera or video frames, recorded keypoints, synthetic hands.

Public API (stable):

- ``make_source(spec, hand="right", **options) -> HandPoseSource``, ``spec`` one of:
  ``synthetic`` / ``synthetic:SEED`` (:class:`~dexhand.teleop.synthetic_hand.SyntheticSource`),
  ``webcam`` / ``webcam:INDEX`` / ``webcam:/dev/videoN`` (LeRobot ``OpenCVCamera`` + MediaPipe),
  ``realsense`` / ``realsense:SERIAL`` (LeRobot ``RealSenseCamera`` RGB + MediaPipe; needs
  ``pyrealsense2``), ``video:PATH`` (a video file + MediaPipe), ``keypoints:PATH.npy``
  (recorded (T, 21, 3) metres, NaN rows = not detected). ``options`` go to the source or its
  frame reader (e.g. ``model_complexity``, ``mirrored``, ``width``, ``fps``, ``realtime``,
  ``loop``, ``seed``); unknown options raise ``TypeError``.
- ``MediaPipeSource(frames, hand="right", model_complexity=1, mirrored=False, ...)``: runs
  ``mp.solutions.hands`` (bundled model, offline) on RGB frames from any ``FrameReader``
  (``VideoFileFrames``, ``OpenCVCameraFrames``, ``RealSenseFrames``) and yields metric world
  keypoints (``multi_hand_world_landmarks``, metres, origin near the hand's centre).
- ``KeypointsFileSource(path, hand="right", fps=None, loop=False)``.
- ``ThreadedSource(source, drop_old=False)``: runs any source's capture + tracking in a
  background thread (the teleoperator uses it for camera and video sources).

Handedness and mirroring: MediaPipe assumes a mirrored (selfie-preview) image, so on a true
camera image (OpenCV webcams, RealSense, ordinary video: ``mirrored=False``, the default) its
"Left"/"Right" label is swapped; the shared video, a right hand filmed from the palm side, is
reported "Left". The source un-swaps the label, and for ``mirrored=True`` frames it also
mirrors the world keypoints (x -> -x) so they keep the real hand's chirality in every case.
The pose's ``handedness`` is the hand the user declared (``hand``): MediaPipe's label flickers
between frames, and a wrong label would mirror the palm frame; the corrected label of the last
frame is in ``source.last_label`` (and, per frame, in ``dexhand track``'s JSON).

Other backends (SMPL-X/MANO via FrankMocap, licence-gated) fit the same ``HandPoseSource``
protocol: anything with ``connect``/``read``/``close`` yielding ``HandPose`` works.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from dexhand.teleop.hand_pose import HandPose, HandPoseSource
from dexhand.teleop.keypoints import N_KEYPOINTS, load_keypoints
from dexhand.teleop.synthetic_hand import SyntheticSource

_NAN_KP = np.full((N_KEYPOINTS, 3), np.nan)


def _check_hand(hand: str) -> str:
    if hand not in ("right", "left"):
        raise ValueError(f"hand must be 'right' or 'left', got {hand!r}")
    return hand


# -- frame readers ----------------------------------------------------------------------------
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
        self._queue: queue.Queue[np.ndarray | None] | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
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
            self._stop.clear()
            self._queue = queue.Queue(maxsize=self.prefetch)
            self._thread = threading.Thread(target=self._decode_loop, daemon=True)
            self._thread.start()

    def _decode_one(self) -> np.ndarray | None:
        import cv2

        ok, bgr = self._cap.read()
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) if ok else None

    def _decode_loop(self) -> None:
        assert self._queue is not None
        while not self._stop.is_set():
            frame = self._decode_one()
            while not self._stop.is_set():
                try:
                    self._queue.put(frame, timeout=0.1)
                    break
                except queue.Full:
                    continue
            if frame is None:
                return

    def read(self) -> np.ndarray | None:
        if self._cap is None:
            raise RuntimeError("VideoFileFrames.read() before open()")
        frame = self._queue.get() if self._queue is not None else self._decode_one()
        if frame is None:
            return None
        if self.realtime:
            wait = self._t0 + self._n / self.fps - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        self._n += 1
        return frame

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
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


# -- MediaPipe --------------------------------------------------------------------------------
class MediaPipeSource:
    """MediaPipe hands on RGB frames; yields world keypoints (m) of one hand per frame."""

    def __init__(
        self,
        frames: FrameReader,
        hand: str = "right",
        model_complexity: int = 1,
        mirrored: bool = False,
        max_num_hands: int = 1,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        video_mode: bool = True,
    ) -> None:
        if model_complexity not in (0, 1):
            raise ValueError(f"model_complexity must be 0 or 1, got {model_complexity}")
        self.frames = frames
        self.hand = _check_hand(hand)
        self.mirrored = mirrored
        self._options = dict(
            static_image_mode=not video_mode,
            max_num_hands=max_num_hands,
            model_complexity=model_complexity,
            min_detection_confidence=min_detection_confidence,
            min_tracking_confidence=min_tracking_confidence,
        )
        self._hands: Any = None
        self._n = 0
        self._t0 = 0.0
        self.last_label: str | None = None  # MediaPipe's label, corrected for mirroring

    @property
    def fps(self) -> float:
        return self.frames.fps

    def connect(self) -> None:
        import mediapipe as mp

        self.frames.open()
        self._hands = mp.solutions.hands.Hands(**self._options)
        self._n, self._t0 = 0, time.monotonic()

    def _label(self, mp_label: str) -> str:
        label = mp_label.lower()
        if not self.mirrored:  # MediaPipe assumes a mirrored image
            label = "left" if label == "right" else "right"
        return label

    def process(self, rgb: np.ndarray) -> tuple[np.ndarray, float, str | None]:
        """Keypoints (21, 3) (NaN if no hand), confidence and corrected label of one frame."""
        if self._hands is None:
            raise RuntimeError("MediaPipeSource.process() before connect()")
        rgb.flags.writeable = False  # lets MediaPipe avoid a copy
        result = self._hands.process(rgb)
        if not result.multi_hand_world_landmarks:
            return _NAN_KP.copy(), 0.0, None
        candidates = []
        for lms, cls in zip(result.multi_hand_world_landmarks, result.multi_handedness,
                            strict=True):  # fmt: skip
            top = cls.classification[0]
            label = self._label(top.label)
            candidates.append((label == self.hand, top.score, label, lms))
        _, score, label, lms = max(candidates, key=lambda c: (c[0], c[1]))
        kp = np.array([[p.x, p.y, p.z] for p in lms.landmark], dtype=float)
        if self.mirrored:
            kp[:, 0] *= -1.0  # back to the real hand's chirality
        return kp, float(score), label

    def read(self) -> HandPose | None:
        if self._hands is None:
            self.connect()
        t0 = time.perf_counter()
        frame = self.frames.read()
        t1 = time.perf_counter()
        if frame is None:
            return None
        kp, score, self.last_label = self.process(frame)
        t2 = time.perf_counter()
        stamp = self._n / self.fps if isinstance(self.frames, VideoFileFrames) else (
            time.monotonic() - self._t0)  # fmt: skip
        self._n += 1
        timings = {"capture": 1000 * (t1 - t0), "tracking": 1000 * (t2 - t1)}
        return HandPose(kp, self.hand, score, stamp, detected=self.last_label is not None,
                        timings_ms=timings)  # fmt: skip

    def close(self) -> None:
        if self._hands is not None:
            self._hands.close()
            self._hands = None
        self.frames.close()


# -- recorded keypoints ---------------------------------------------------------------------
class KeypointsFileSource:
    """Recorded keypoints as a HandPoseSource; rows with any NaN are 'not detected'."""

    def __init__(
        self,
        path: str | Path,
        hand: str = "right",
        fps: float | None = None,
        loop: bool = False,
        realtime: bool = False,
    ) -> None:
        self.path = Path(path)
        self.hand = _check_hand(hand)
        self._fps = fps
        self.loop = loop
        self.realtime = realtime
        self.keypoints: np.ndarray | None = None
        self.fps = fps or 30.0
        self._i = 0
        self._t0 = 0.0

    def connect(self) -> None:
        self.keypoints, meta = load_keypoints(self.path)
        self.fps = float(self._fps or meta.get("fps") or 30.0)
        self._i, self._t0 = 0, time.monotonic()

    def read(self) -> HandPose | None:
        if self.keypoints is None:
            self.connect()
        assert self.keypoints is not None
        n = len(self.keypoints)
        if self._i >= n and not (self.loop and n):
            return None
        if self.realtime:
            wait = self._t0 + self._i / self.fps - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        kp = self.keypoints[self._i % n].copy()
        stamp = self._i / self.fps
        self._i += 1
        ok = bool(np.isfinite(kp).all())
        return HandPose(kp if ok else _NAN_KP.copy(), self.hand, 1.0 if ok else 0.0, stamp,
                        detected=ok, timings_ms={"tracking": 0.0})  # fmt: skip

    def close(self) -> None:
        self.keypoints = None


# -- background tracking ---------------------------------------------------------------------
class ThreadedSource:
    """Runs another source's ``read`` (capture + MediaPipe) in a background thread.

    The tracking of frame t+1 then overlaps the filter, retargeting and robot I/O of frame t
    (MediaPipe's C++ graph releases the GIL). ``drop_old=False`` (files) hands over every
    frame in order, blocking while the queue is full; ``drop_old=True`` (live cameras) keeps
    only the newest pose, so a slow consumer sees fresh poses rather than a growing backlog.
    ``read`` returns None once the wrapped source has ended; errors of the thread re-raise.
    """

    def __init__(self, source: HandPoseSource, drop_old: bool = False, depth: int = 2) -> None:
        self.source = source
        self.drop_old = drop_old
        self.depth = 1 if drop_old else max(1, depth)
        self._queue: queue.Queue[Any] | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._ended = False

    def __getattr__(self, name: str) -> Any:  # fps, last_label, hand, ... of the wrapped source
        if name == "source":
            raise AttributeError(name)
        return getattr(self.source, name)

    def connect(self) -> None:
        self.source.connect()
        self._stop.clear()
        self._ended = False
        self._queue = queue.Queue(maxsize=self.depth)
        self._thread = threading.Thread(target=self._loop, name="hand-tracking", daemon=True)
        self._thread.start()

    def _put(self, item: Any) -> bool:
        assert self._queue is not None
        while not self._stop.is_set():
            if self.drop_old:
                with contextlib.suppress(queue.Empty):
                    self._queue.get_nowait()  # keep only the newest
            try:
                self._queue.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _loop(self) -> None:
        try:
            while not self._stop.is_set():
                pose = self.source.read()
                if not self._put(pose) or pose is None:
                    return
        except BaseException as err:  # handed to the consumer, not lost in the thread
            self._put(err)

    def read(self) -> HandPose | None:
        if self._queue is None:
            self.connect()
        if self._ended:
            return None
        item = self._queue.get()
        if isinstance(item, BaseException):
            self._ended = True
            raise item
        if item is None:
            self._ended = True
        return item

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._queue = None
        self.source.close()


# -- factory --------------------------------------------------------------------------------
_FRAME_OPTIONS = {"width", "height", "fps", "realtime", "prefetch"}
SPEC_HELP = ("synthetic[:SEED], webcam[:INDEX|DEVICE], realsense[:SERIAL], video:PATH, "
             "keypoints:PATH.npy")  # fmt: skip


def make_source(spec: str, hand: str = "right", **options: Any) -> HandPoseSource:
    """Build a hand-pose source from a spec string (see the module docstring)."""
    _check_hand(hand)
    kind, _, arg = str(spec).strip().partition(":")
    kind = kind.lower()
    if kind == "synthetic":
        if arg:
            options.setdefault("seed", _int(arg, spec))
        return SyntheticSource(hand=hand, **options)
    if kind == "keypoints":
        if not arg:
            raise ValueError(f"source {spec!r}: give a file, keypoints:PATH.npy")
        return KeypointsFileSource(arg, hand=hand, **options)
    frame_opts = {k: options.pop(k) for k in list(options) if k in _FRAME_OPTIONS}
    if kind == "video":
        if not arg:
            raise ValueError(f"source {spec!r}: give a file, video:PATH")
        frames: FrameReader = VideoFileFrames(arg, **frame_opts)
    elif kind == "webcam":
        frame_opts.pop("realtime", None)
        camera: int | Path = int(arg) if arg.isdigit() else Path(arg) if arg else 0
        frames = OpenCVCameraFrames(camera, **frame_opts)
    elif kind == "realsense":
        frame_opts.pop("realtime", None)
        frames = RealSenseFrames(arg or "", **frame_opts)
    else:
        raise ValueError(f"unknown hand-pose source {spec!r}; expected {SPEC_HELP}")
    return MediaPipeSource(frames, hand=hand, **options)


def _int(text: str, spec: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"source {spec!r}: {text!r} is not an integer") from None
