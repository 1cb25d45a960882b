"""Hand-pose sources: MediaPipe on camera or video frames, recorded keypoints, synthetic hands.

Public API (stable):

- ``make_source(spec, hand="right", **options) -> HandPoseSource``, ``spec`` one of:
  ``synthetic`` / ``synthetic:SEED`` (:class:`SyntheticSource`),
  ``webcam`` / ``webcam:INDEX`` / ``webcam:/dev/videoN`` (LeRobot ``OpenCVCamera`` + MediaPipe),
  ``realsense`` / ``realsense:SERIAL`` (LeRobot ``RealSenseCamera`` RGB + MediaPipe; needs
  ``pyrealsense2``), ``video:PATH`` (a video file + MediaPipe), ``keypoints:PATH.npy``
  (recorded (T, 21, 3) metres, NaN rows = not detected), ``operator`` / ``operator:SEED``
  (:class:`~dexhand.people.scene_operator.SceneOperator`: a synthetic person doing the
  object task of the robot it is bound to). ``options`` go to the source or its
  frame reader (e.g. ``model_complexity``, ``mirrored``, ``width``, ``fps``, ``realtime``,
  ``loop``, ``seed``); unknown options raise ``TypeError``.
- ``MediaPipeSource(frames, hand="right", model_complexity=1, mirrored=False, ...)``: runs
  ``mp.solutions.hands`` (bundled model, offline) on RGB frames from any ``FrameReader``
  (:mod:`dexhand.teleop.frames`: ``VideoFileFrames``, ``OpenCVCameraFrames``,
  ``RealSenseFrames``) and yields metric world
  keypoints (``multi_hand_world_landmarks``, metres, origin near the hand's centre).
- ``KeypointsFileSource(path, hand="right", fps=None, loop=False)``.
- ``SyntheticSource(seed=0, hand="right", dropout=0.0, ...)``: streams a seeded
  :class:`~dexhand.people.synthetic_hand.SyntheticHand` (the demo's default source).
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

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dexhand.teleop.frames import FrameReader, OpenCVCameraFrames, RealSenseFrames, VideoFileFrames
from dexhand.teleop.hand_pose import HandPose, HandPoseSource, check_hand
from dexhand.teleop.keypoints import N_KEYPOINTS, load_keypoints
from dexhand.teleop.streaming import Producer, pace

_NAN_KP = np.full((N_KEYPOINTS, 3), np.nan)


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
        keep_image: bool = False,
    ) -> None:
        if model_complexity not in (0, 1):
            raise ValueError(f"model_complexity must be 0 or 1, got {model_complexity}")
        self.frames = frames
        self.hand = check_hand(hand)
        self.mirrored = mirrored
        self._options = dict(
            static_image_mode=not video_mode,
            max_num_hands=max_num_hands,
            model_complexity=model_complexity,
            min_detection_confidence=min_detection_confidence,
            min_tracking_confidence=min_tracking_confidence,
        )
        self.keep_image = keep_image  # each HandPose carries its frame and image landmarks
        self._image_points: np.ndarray | None = None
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
        self._image_points = None
        if not result.multi_hand_world_landmarks:
            return _NAN_KP.copy(), 0.0, None
        candidates = []
        for lms, cls, image_lms in zip(result.multi_hand_world_landmarks,
                                       result.multi_handedness, result.multi_hand_landmarks,
                                       strict=True):  # fmt: skip
            top = cls.classification[0]
            label = self._label(top.label)
            candidates.append((label == self.hand, top.score, label, lms, image_lms))
        _, score, label, lms, image_lms = max(candidates, key=lambda c: (c[0], c[1]))
        kp = np.array([[p.x, p.y, p.z] for p in lms.landmark], dtype=float)
        if self.keep_image:
            h, w = rgb.shape[:2]
            self._image_points = np.array([[p.x * w, p.y * h] for p in image_lms.landmark])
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
        pose = HandPose(kp, self.hand, score, stamp, detected=self.last_label is not None,
                        timings_ms=timings, captured_at=t1)  # fmt: skip
        if self.keep_image:
            points = self._image_points
            pose.image = frame
            pose.image_points = np.full((21, 2), np.nan) if points is None else points
        return pose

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
        self.hand = check_hand(hand)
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
            pace(self._t0, self._i, self.fps)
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
        self._producer: Producer | None = None
        self._ended = False

    def __getattr__(self, name: str) -> Any:  # fps, last_label, hand, ... of the wrapped source
        if name == "source":
            raise AttributeError(name)
        return getattr(self.source, name)

    def connect(self) -> None:
        self.source.connect()
        self._ended = False
        self._producer = Producer(self.source.read, self.depth, self.drop_old, "hand-tracking")

    def read(self) -> HandPose | None:
        if self._producer is None:
            self.connect()
        assert self._producer is not None
        if self._ended:
            return None
        try:
            pose = self._producer.get()
        except BaseException:
            self._ended = True
            raise
        self._ended = pose is None
        return pose

    def close(self) -> None:
        if self._producer is not None:
            self._producer.stop(timeout=5.0)
            self._producer = None
        self.source.close()


# -- factory --------------------------------------------------------------------------------
_FRAME_OPTIONS = {"width", "height", "fps", "realtime", "prefetch"}
_PEOPLE = ("synthetic", "operator")  # registered by dexhand.people (the layer above this one)
# Seeded sources other layers add: kind -> factory(hand=..., seed=..., **options).
_SEEDED_KINDS: dict[str, Callable[..., HandPoseSource]] = {}


def register_source(kind: str, factory: Callable[..., HandPoseSource]) -> None:
    """Add a seeded source kind (``kind`` or ``kind:SEED``) to :func:`make_source`; the
    stand-ins for a person (:mod:`dexhand.people`) add ``synthetic`` and ``operator``."""
    _SEEDED_KINDS[kind.lower()] = factory


SPEC_HELP = ("synthetic[:SEED], operator[:SEED], webcam[:INDEX|DEVICE], realsense[:SERIAL], "
             "video:PATH, keypoints:PATH.npy")  # fmt: skip


def make_source(spec: str, hand: str = "right", **options: Any) -> HandPoseSource:
    """Build a hand-pose source from a spec string (see the module docstring)."""
    check_hand(hand)
    kind, _, arg = str(spec).strip().partition(":")
    kind = kind.lower()
    if kind in _SEEDED_KINDS:
        if arg:
            options.setdefault("seed", _int(arg, spec))
        return _SEEDED_KINDS[kind](hand=hand, **options)
    if kind in _PEOPLE:
        raise ValueError(
            f"source {spec!r} is a stand-in for a person from dexhand.people: import "
            "dexhand.people first (the LeRobot plugin and the dexhand CLI do)"
        )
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
