"""Hand-pose sources: MediaPipe on the shared video (detection, handedness, mirroring, metric
keypoints), recorded keypoints files, the source factory and ``dexhand track``."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from dexhand.teleop.frames import OpenCVCameraFrames, VideoFileFrames
from dexhand.teleop.hand_pose import HandPose
from dexhand.teleop.keypoints import TIPS, load_keypoints
from dexhand.teleop.palm_frame import palm_size, to_palm
from dexhand.teleop.sources import KeypointsFileSource, MediaPipeSource, ThreadedSource, make_source


class ListFrames:
    """A FrameReader over given RGB frames."""

    fps = 30.0

    def __init__(self, frames: list[np.ndarray]) -> None:
        self.frames = frames
        self._i = 0

    def open(self) -> None:
        self._i = 0

    def read(self) -> np.ndarray | None:
        if self._i >= len(self.frames):
            return None
        self._i += 1
        return self.frames[self._i - 1].copy()

    def close(self) -> None:
        pass


def _frames(video, indices) -> list[np.ndarray]:
    reader = VideoFileFrames(video, prefetch=0)
    reader.open()
    out, i = [], 0
    wanted = set(indices)
    while len(out) < len(wanted):
        frame = reader.read()
        assert frame is not None
        if i in wanted:
            out.append(frame)
        i += 1
    reader.close()
    return out


def _run(source: MediaPipeSource) -> tuple[np.ndarray, list[str | None]]:
    source.connect()
    kps, labels = [], []
    while (pose := source.read()) is not None:
        kps.append(pose.keypoints)
        labels.append(source.last_label)
    source.close()
    return np.array(kps), labels


def test_mediapipe_tracks_the_shared_video(tracked_hand_video):
    kp, meta = tracked_hand_video
    assert kp.shape == (621, 21, 3) and kp.dtype == np.float32
    detected = np.array(meta["detected"])
    assert detected.mean() >= 0.95
    assert np.isfinite(kp[detected]).all() and np.isnan(kp[~detected]).all()
    labels = [lb for lb, d in zip(meta["labels"], detected, strict=True) if d]
    assert np.mean([lb == "right" for lb in labels]) >= 0.95  # a right hand, from the front
    sizes = palm_size(kp[detected].astype(float))
    assert 0.07 < np.median(sizes) < 0.12  # metres: a real wrist-to-middle-knuckle length
    # chirality: in the right hand's palm frame bent fingertips lie in front of the palm (+x)
    tips_x = to_palm(kp[detected].astype(float), "right")[
        :, [TIPS[f] for f in ("index", "middle", "ring")], 0
    ]
    assert np.median(tips_x) > 0.01
    assert len(meta["ms_per_frame"]) == 621 and meta["fps"] == pytest.approx(30.0)
    np.testing.assert_allclose(np.diff(meta["timestamps"]), 1 / 30, atol=1e-5)


def test_mirrored_frames_give_the_same_hand(hand_video):
    frames = _frames(hand_video, range(0, 600, 60))
    flipped = [np.ascontiguousarray(f[:, ::-1]) for f in frames]
    opts = dict(video_mode=False, model_complexity=1)
    kp, labels = _run(MediaPipeSource(ListFrames(frames), **opts))
    kp_m, labels_m = _run(MediaPipeSource(ListFrames(flipped), mirrored=True, **opts))
    _, labels_wrong = _run(MediaPipeSource(ListFrames(flipped), mirrored=False, **opts))
    assert labels.count("right") >= 9 and labels_m.count("right") >= 9
    assert labels_wrong.count("left") >= 9  # a mirrored right hand looks like a left hand
    ok = np.isfinite(kp).all((1, 2)) & np.isfinite(kp_m).all((1, 2))
    assert ok.sum() >= 9
    err = np.linalg.norm(to_palm(kp[ok]) - to_palm(kp_m[ok]), axis=-1)
    assert np.median(err) < 0.01  # metres; without un-mirroring the palm normal would flip
    unmirrored = kp_m[ok].copy()
    unmirrored[..., 0] *= -1.0
    assert np.median(np.linalg.norm(to_palm(kp[ok]) - to_palm(unmirrored), axis=-1)) > 0.015


def test_keypoints_file_source(tmp_path):
    kp = np.random.default_rng(0).normal(size=(5, 21, 3)) * 0.05
    kp[2] = np.nan
    path = tmp_path / "kp.npy"
    np.save(path, kp)
    (tmp_path / "kp.npy.json").write_text(json.dumps({"fps": 20.0}))
    src = make_source(f"keypoints:{path}", hand="left", loop=True)
    assert isinstance(src, KeypointsFileSource)
    src.connect()
    poses = [src.read() for _ in range(7)]
    assert [p.detected for p in poses] == [True, True, False, True, True, True, True]
    np.testing.assert_allclose(poses[6].keypoints, kp[1])  # looped
    np.testing.assert_allclose([p.timestamp for p in poses], np.arange(7) / 20.0)
    assert poses[0].handedness == "left" and poses[2].confidence == 0.0
    once = KeypointsFileSource(path)
    once.connect()
    assert [once.read() is None for _ in range(6)] == [False] * 5 + [True]
    np.save(tmp_path / "bad.npy", np.zeros((5, 20, 3)))
    with pytest.raises(ValueError, match=r"expected keypoints of shape \(T, 21, 3\)"):
        load_keypoints(tmp_path / "bad.npy")
    with pytest.raises(FileNotFoundError, match="keypoints file not found"):
        make_source(f"keypoints:{tmp_path / 'missing.npy'}").connect()


def test_make_source_rejects_bad_specs(tmp_path):
    bad = [  # (spec, options, error, message)
        ("kinect", {}, ValueError, "unknown hand-pose source 'kinect'"),
        ("video:", {}, ValueError, "give a file, video:PATH"),
        ("synthetic:x", {}, ValueError, "'x' is not an integer"),
        ("synthetic", {"hand": "both"}, ValueError, "hand must be 'right' or 'left'"),
        ("synthetic", {"colour": "blue"}, TypeError, None),  # an unknown option
    ]
    for spec, options, error, message in bad:
        with pytest.raises(error, match=message):
            make_source(spec, **options)
    with pytest.raises(FileNotFoundError, match="video file not found"):
        make_source(f"video:{tmp_path / 'none.mp4'}").connect()
    from lerobot.utils.import_utils import _pyrealsense2_available

    if not _pyrealsense2_available:
        with pytest.raises(RuntimeError, match="needs pyrealsense2"):
            make_source("realsense")


def test_track_command_writes_keypoints_and_sidecar(hand_video, tmp_path, capsys):
    from dexhand.lerobot_ext.cli import main

    out = tmp_path / "kp.npy"
    rc = main(["track", "--video", str(hand_video), "--output", str(out), "--max-frames", "4",
               "--quiet", "--model-complexity", "0"])  # fmt: skip
    assert rc == 0
    kp = np.load(out)
    meta = json.loads((tmp_path / "kp.npy.json").read_text())
    assert kp.shape == (4, 21, 3)
    assert len(meta["detected"]) == len(meta["ms_per_frame"]) == len(meta["timestamps"]) == 4
    assert meta["hand"] == "right" and meta["units"] == "m" and meta["model_complexity"] == 0
    assert "4 frames" in capsys.readouterr().out
    assert main(["track", "--video", str(tmp_path / "no.mp4"), "--output", str(out)]) == 2
    assert "video file not found" in capsys.readouterr().err


class _Failing:
    fps = 30.0

    def connect(self) -> None:
        pass

    def read(self):
        raise RuntimeError("camera unplugged")

    def close(self) -> None:
        pass


class _LiveCamera:
    """Yields ``n`` poses (keypoints all equal to the frame number), then blocks in ``read``
    (as a camera waiting for its next frame) until ``release`` is set, then ends."""

    fps = 30.0

    def __init__(self, n: int) -> None:
        self.n, self.i = n, 0
        self.waiting, self.release = threading.Event(), threading.Event()

    def connect(self) -> None:
        pass

    def read(self) -> HandPose | None:
        if self.i < self.n:
            self.i += 1
            return HandPose(np.full((21, 3), float(self.i - 1)), "right", 1.0, self.i / 30.0)
        self.waiting.set()
        self.release.wait(5.0)
        return None

    def close(self) -> None:
        self.release.set()


def test_threaded_source_keeps_order_or_only_the_newest(tmp_path):
    kp = np.arange(40 * 63, dtype=float).reshape(40, 21, 3)
    path = tmp_path / "kp.npy"
    np.save(path, kp)
    src = ThreadedSource(KeypointsFileSource(path), drop_old=False)
    src.connect()
    assert src.fps == 30.0  # attributes of the wrapped source
    poses = []
    while (pose := src.read()) is not None:
        poses.append(pose)
    assert src.read() is None  # stays ended
    src.close()
    np.testing.assert_array_equal(np.array([p.keypoints for p in poses]), kp)  # all, in order
    # A live camera that has produced 40 frames while the consumer was busy, and waits for
    # the next one: the consumer must get only the newest (39), then nothing stale.
    camera = _LiveCamera(40)
    live = ThreadedSource(camera, drop_old=True)
    live.connect()
    assert camera.waiting.wait(5.0)  # all 40 handed to the thread's queue
    newest = live.read()
    camera.release.set()  # the camera stops: the stream ends
    rest = live.read()
    live.close()
    assert newest is not None and newest.keypoints[0, 0] == 39.0
    assert rest is None  # nothing older was kept behind the newest
    broken = ThreadedSource(_Failing())
    broken.connect()
    with pytest.raises(RuntimeError, match="camera unplugged"):
        broken.read()
    broken.close()


def test_lerobot_opencv_camera_frames(hand_video):
    """The webcam path: LeRobot's OpenCVCamera (here on a file, as it accepts paths)."""
    src = make_source(f"webcam:{hand_video}", model_complexity=0)
    assert isinstance(src.frames, OpenCVCameraFrames)
    src.connect()
    poses = [src.read() for _ in range(3)]
    src.close()
    assert src.fps == pytest.approx(30.0)
    assert all(p.detected and p.keypoints.shape == (21, 3) for p in poses)
    assert src.last_label == "right"
    assert all(p.timings_ms["capture"] >= 0 and p.timings_ms["tracking"] > 0 for p in poses)
