"""The gesture teleoperator: a human hand seen by a camera drives the robot hand.

``DexHandGesture`` (``--teleop.type=dexhand_gesture``) chains a hand-pose source
(:mod:`dexhand.teleop.sources`), the human palm frame (:mod:`dexhand.teleop.palm_frame`), a
filter on the human keypoints (:mod:`dexhand.teleop.filters`, the paper's order: filter the
human pose, then retarget) and the retargeter (:mod:`dexhand.teleop.retarget.retargeter`).
``get_action()`` returns exactly the robot's ``<joint>.pos`` keys in degrees, inside the joint
limits and never NaN. When tracking is lost it holds the last pose for ``hold_s``, then eases
to the rest pose over ``ease_s``; when the hand is found again it blends back in over
``reacquire_s``. Times are the source's own timestamps, so a video or keypoints file behaves
the same at any processing speed. ``latency_stats()`` gives per-stage timings (capture,
tracking, filter, retarget, total) over the last ``stats_window`` frames.

Recordings keep the human hand: ``recorded_features`` names the per-frame feature
``HUMAN_KEYPOINTS`` (the source's 21 x 3 keypoints in metres, NaN while the hand is lost) and
``recorded_frame()`` gives it for the last ``get_action``; lerobot-record adds both to the
dataset through :func:`dexhand.lerobot_compat.install_teleop_recording`.
"""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from typing import Any

import numpy as np
from lerobot.teleoperators import Teleoperator
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected

from dexhand.robots.model.hand_config import load_hand_config
from dexhand.teleop.config_gesture_teleop import DexHandGestureConfig
from dexhand.teleop.filters import make_filter
from dexhand.teleop.hand_pose import HandPose, HandPoseSource
from dexhand.teleop.palm_frame import to_palm
from dexhand.teleop.sources import ThreadedSource, make_source

STAGES = ("capture", "tracking", "filter", "retarget", "total")
# The dataset feature of the human keypoints behind each action. Not under ``observation.``:
# lerobot makes every ``observation.*`` feature a policy input, and a deployed policy never sees
# a human hand; ``dataset_to_policy_features`` skips this key, so training ignores it.
HUMAN_KEYPOINTS = "teleop.human_keypoints"
KEYPOINTS_FEATURE = {"dtype": "float32", "shape": (21, 3), "names": ["keypoint", "xyz"]}
__all__ = ["DexHandGesture", "DexHandGestureConfig", "SourceEnded", "STAGES", "HUMAN_KEYPOINTS"]


class SourceEnded(StopIteration):
    """A finite source (video or keypoints file) has no more frames (``stop_at_end``)."""


def _smoothstep(s: float) -> float:
    s = min(1.0, max(0.0, s))
    return s * s * (3.0 - 2.0 * s)


def retarget_settings(cfg: DexHandGestureConfig) -> Any:
    """The ``RetargetConfig`` of the config: YAML preset (or packaged default) plus overrides."""
    from dexhand.teleop.retarget.config import load_retarget_config

    rcfg = load_retarget_config(cfg.retarget_config)
    overrides = {k: getattr(cfg, k) for k in ("alpha", "beta") if getattr(cfg, k) is not None}
    overrides.update(cfg.retarget_options)
    known = {f.name for f in dataclasses.fields(rcfg)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(
            f"teleop.retarget_options: unknown settings {unknown}; known: {sorted(known)}"
        )
    if overrides:
        rcfg = dataclasses.replace(rcfg, **overrides)
    return rcfg


def build_retargeter(cfg: DexHandGestureConfig, hand_config: Any) -> Any:
    """The retargeter of the config: YAML preset (or packaged default) plus overrides."""
    from dexhand.teleop.retarget.retargeter import Retargeter

    return Retargeter(retarget_settings(cfg), hand_config)


class LatencyStats:
    """Rolling per-stage timings (ms) and counters of the teleoperator."""

    def __init__(self, window: int) -> None:
        self.samples = {s: deque(maxlen=window) for s in STAGES}
        self.frames = 0
        self.detected = 0
        self.started = time.perf_counter()

    def add(self, timings: dict[str, float], detected: bool) -> None:
        self.frames += 1
        self.detected += int(detected)
        for stage, ms in timings.items():
            if stage in self.samples:
                self.samples[stage].append(float(ms))

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for stage, values in self.samples.items():
            if values:
                arr = np.fromiter(values, float)
                out[stage] = {
                    "mean_ms": float(arr.mean()),
                    "p50_ms": float(np.percentile(arr, 50)),
                    "p95_ms": float(np.percentile(arr, 95)),
                    "max_ms": float(arr.max()),
                    "n": len(arr),
                }
        wall = time.perf_counter() - self.started
        out["frames"] = self.frames
        out["detection_rate"] = self.detected / self.frames if self.frames else 0.0
        out["frames_per_s"] = self.frames / wall if wall > 0 else 0.0
        return out


class DexHandGesture(Teleoperator):
    """Gesture teleoperator; see the module docstring."""

    config_class = DexHandGestureConfig
    name = "dexhand_gesture"

    def __init__(self, config: DexHandGestureConfig) -> None:
        super().__init__(config)
        self.config = config
        self.hand_config = load_hand_config(config.hand_config, config.convention)
        self.joint_names = list(self.hand_config.joint_names)
        self.keys = [f"{n}.pos" for n in self.joint_names]
        self.lower = np.degrees(self.hand_config.lower)
        self.upper = np.degrees(self.hand_config.upper)
        self.rest = self._rest_pose(config.rest_pose)
        self.source: HandPoseSource | None = None
        self.retargeter: Any = None
        self.filter = make_filter(config.filter)
        self.stats = LatencyStats(config.stats_window)
        self.last_pose: HandPose | None = None
        self.last_timings: dict[str, float] = {}
        self.state = "rest"  # tracking | holding | easing | rest | reacquiring
        self.keypoints = np.full((21, 3), np.nan, np.float32)  # behind the last action
        self.robot: Any = None  # the robot a scene-reading source looks at (bind_robot)
        self._person: int | None = None  # the source's episode (a new person: start afresh)
        self._viewing = bool(config.display or config.display_save)
        self.view: Any = None  # the operator's rerun view (connect(), when asked for)
        self._reset_state()

    # -- setup ------------------------------------------------------------------------------
    def _rest_pose(self, rest: list[float] | None) -> np.ndarray:
        n = len(self.joint_names)
        q = np.zeros(n) if rest is None else np.asarray(rest, dtype=float)
        if q.shape != (n,) or not np.isfinite(q).all():
            raise ValueError(
                f"teleop.rest_pose must be {n} finite angles in degrees (servo-ID order), "
                f"got {rest!r}"
            )
        return np.clip(q, self.lower, self.upper)

    def _reset_state(self) -> None:
        self.output = self.rest.copy()  # last emitted action, degrees
        self.held = self.rest.copy()  # pose held when tracking was lost
        self.tracked = self.rest.copy()  # last retargeted pose
        self._t = 0.0  # source time of the last frame (s)
        self._t_seen: float | None = None  # source time of the last detected frame
        self._blend_from: np.ndarray | None = None  # output when the hand was found again
        self._t_found = 0.0
        self._ended = False
        self._offset = 0.0  # added to a looped source's timestamps to keep time monotonic

    def _make_source(self) -> HandPoseSource:
        cfg = self.config
        kind = cfg.source.strip().partition(":")[0].lower()
        opts: dict[str, Any] = dict(cfg.source_options)
        if kind in ("synthetic", "operator"):
            if not cfg.source.strip().partition(":")[2]:  # synthetic:SEED names its own seed
                opts.setdefault("seed", cfg.seed)
            opts.setdefault("dropout", cfg.dropout)
            opts.setdefault("realtime", cfg.realtime)
        if kind == "operator":  # it checks its hand through this teleoperator's retargeting
            opts.setdefault("retarget", retarget_settings(cfg))
            opts.setdefault("filter", cfg.filter)
            opts.setdefault("hand_config", self.hand_config)
        elif kind in ("video", "keypoints"):
            opts.setdefault("realtime", cfg.realtime)
            if kind == "keypoints":
                opts.setdefault("loop", cfg.loop)
        tracked = kind in ("video", "webcam", "realsense")  # MediaPipe on camera frames
        if tracked:
            opts.setdefault("model_complexity", cfg.model_complexity)
            opts.setdefault("mirrored", cfg.mirrored)
            opts.setdefault("keep_image", self._viewing)
        source = make_source(cfg.source, hand=cfg.hand, **opts)
        if tracked and cfg.threaded:  # a file hands over every frame; a live camera the newest
            source = ThreadedSource(source, drop_old=kind != "video" or cfg.realtime)
        return source

    # -- Teleoperator interface -------------------------------------------------------------
    @property
    def action_features(self) -> dict[str, type]:
        return {k: float for k in self.keys}

    @property
    def feedback_features(self) -> dict[str, type]:
        return {}

    @property
    def recorded_features(self) -> dict[str, dict]:
        """Dataset features this teleoperator adds to a recording (LeRobot feature specs)."""
        return {HUMAN_KEYPOINTS: dict(KEYPOINTS_FEATURE)}

    def recorded_frame(self) -> dict[str, np.ndarray]:
        """The human keypoints behind the last ``get_action`` (NaN: the hand was lost)."""
        return {HUMAN_KEYPOINTS: self.keypoints.copy()}

    @property
    def is_connected(self) -> bool:
        return self.source is not None

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to calibrate: the retargeter estimates the human hand size online."""

    def bind_robot(self, robot: Any) -> None:
        """The robot this teleoperator drives, for a source that looks at its scene
        (``operator``); other sources ignore it. lerobot-record's recording patch calls it."""
        self.robot = robot
        bind = getattr(self.source, "bind_robot", None)
        if callable(bind):
            bind(robot)

    def configure(self) -> None:
        """Nothing to configure beyond the config."""

    @check_if_already_connected
    def connect(self, calibrate: bool = True) -> None:
        self.retargeter = build_retargeter(self.config, self.hand_config)
        self.retargeter.reset(np.radians(self.rest))
        source = self._make_source()
        if self.robot is not None and callable(getattr(source, "bind_robot", None)):
            source.bind_robot(self.robot)
        source.connect()
        self.source = source
        if self._viewing:
            from dexhand.teleop.operator_view import OperatorView

            self.view = OperatorView(spawn=self.config.display, save=self.config.display_save)
        self._person = None
        self.filter.reset()
        self.stats = LatencyStats(self.config.stats_window)
        self._reset_state()

    @check_if_not_connected
    def get_action(self) -> dict[str, float]:
        start = time.perf_counter()
        pose = self._read()
        self._new_person()
        timings = dict(pose.timings_ms) if pose is not None else {}
        if pose is not None and pose.detected and np.isfinite(pose.keypoints).all():
            self.keypoints = np.asarray(pose.keypoints, np.float32).reshape(21, 3).copy()
            q = self._track(pose, timings)
        else:
            self.keypoints = np.full((21, 3), np.nan, np.float32)
            q = self._lost()
        q = np.where(np.isfinite(q), q, self.output)  # never NaN
        self.output = np.clip(q, self.lower, self.upper)
        timings["total"] = 1000.0 * (time.perf_counter() - start)
        self.last_timings = timings  # this frame's stages (ms), for a view or a benchmark
        self.stats.add(timings, pose is not None and pose.detected)
        if self.view is not None:
            self.view.log(self, timings)
        return {k: float(v) for k, v in zip(self.keys, self.output, strict=True)}

    def send_feedback(self, feedback: dict[str, Any]) -> None:
        """The human hand takes no feedback."""

    @check_if_not_connected
    def disconnect(self) -> None:
        source, self.source = self.source, None
        source.close()
        view, self.view = self.view, None
        if view is not None:
            view.close()

    # -- pipeline -----------------------------------------------------------------------------
    def _new_person(self) -> None:
        """A source whose ``episode`` changed shows another person (the operator draws one per
        robot episode, the robot reset to rest): estimate the hand size anew, from rest."""
        person = getattr(self.source, "episode", None)
        if person is None or person == self._person:
            return
        self._person = person
        self.retargeter.reset(np.radians(self.rest))
        self.filter.reset()
        self._reset_state()

    def _read(self) -> HandPose | None:
        """Next pose; at the end of a finite source: restart (loop), raise, or None (lost)."""
        if self._ended:
            return None
        pose = self.source.read()
        if pose is None and self.config.loop:
            self.source.close()
            self.source.connect()
            pose = self.source.read()
        if pose is None:
            self._ended = True
            if self.config.stop_at_end:
                raise SourceEnded(f"source {self.config.source!r} has no more frames")
            return None
        pose.timestamp += self._offset
        if pose.timestamp < self._t:  # a looped source restarts its clock: keep ours monotonic
            step = 1.0 / float(getattr(self.source, "fps", 30.0) or 30.0)
            self._offset += self._t - pose.timestamp + step
            pose.timestamp = self._t + step
        self.last_pose = pose
        return pose

    def _track(self, pose: HandPose, timings: dict[str, float]) -> np.ndarray:
        t0 = time.perf_counter()
        kp = to_palm(pose.keypoints, self.config.hand)  # a left hand now looks like a right
        kp = self.filter(kp, pose.timestamp)
        t1 = time.perf_counter()
        q = np.degrees(self.retargeter.retarget(kp, "right"))
        t2 = time.perf_counter()
        timings["filter"] = 1000.0 * (t1 - t0)
        timings["retarget"] = 1000.0 * (t2 - t1)
        if not np.isfinite(q).all():  # the retargeter promises this never happens
            q = self.tracked
        was_away = self.state in ("easing", "rest") and self._t_seen is not None
        if was_away and self.config.reacquire_s > 0:
            self._blend_from, self._t_found = self.output.copy(), pose.timestamp
        self._t = self._t_seen = pose.timestamp
        self.tracked = q
        if self._blend_from is not None:
            s = (pose.timestamp - self._t_found) / self.config.reacquire_s
            if s < 1.0:
                self.state = "reacquiring"
                return self._blend_from + _smoothstep(s) * (q - self._blend_from)
            self._blend_from = None
        self.state = "tracking"
        return q

    def _lost(self) -> np.ndarray:
        """Hold the last pose, then ease to rest (source time; 1/fps per call after the end)."""
        pose = self.last_pose
        if pose is not None and not self._ended and pose.timestamp > self._t:
            self._t = pose.timestamp
        else:
            self._t += 1.0 / float(getattr(self.source, "fps", 30.0) or 30.0)
        if self._t_seen is None:  # never seen a hand: stay at rest
            self.state = "rest"
            return self.rest.copy()
        if self.state in ("tracking", "reacquiring"):
            self.held = self.output.copy()
        self._blend_from = None
        away = self._t - self._t_seen
        if away <= self.config.hold_s:
            self.state = "holding"
            return self.held.copy()
        s = (away - self.config.hold_s) / self.config.ease_s if self.config.ease_s > 0 else 1.0
        self.state = "easing" if s < 1.0 else "rest"
        return self.held + _smoothstep(s) * (self.rest - self.held)

    # -- introspection ------------------------------------------------------------------------
    def latency_stats(self) -> dict[str, Any]:
        """Per-stage ms (mean, p50, p95, max), frames, detection rate, frames per second."""
        return self.stats.summary()
