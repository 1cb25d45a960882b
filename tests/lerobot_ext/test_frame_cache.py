"""The frame cache (lerobot_ext/frame_cache.py): every sample as lerobot decodes it, also after
the dataset grows by a resumed recording; the same training, step for step."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
import torch
from pipeline_fixtures import require_lerobot_datasets

require_lerobot_datasets()

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402
from toy_dataset import VISION_TASK, make_toy_vision_dataset, toy_marker_image  # noqa: E402

from dexhand.lerobot_ext import frame_cache  # noqa: E402
from dexhand.lerobot_ext.registrations import register_all  # noqa: E402

CAMERA = "observation.images.palm"
ACTIONS = {"action": [i / 30 for i in range(10)]}  # dexbc's chunk: windows on the action only


def _open(root) -> LeRobotDataset:
    return LeRobotDataset(f"local/{root.name}", root=root, delta_timestamps=ACTIONS)


def _as_decoded(sample: dict) -> dict:
    """A cached sample with its uint8 frame turned into floats, as lerobot-train's loop does
    for the whole batch."""
    out = dict(sample)
    assert out[CAMERA].dtype == torch.uint8
    out[CAMERA] = out[CAMERA].to(torch.float32) / 255.0
    return out


def _assert_same(plain: list[dict], cached: list[dict]) -> None:
    assert len(plain) == len(cached)
    for i, (a, b) in enumerate(zip(plain, cached, strict=True)):
        b = _as_decoded(b)
        assert a.keys() == b.keys(), i
        for key, value in a.items():
            if isinstance(value, torch.Tensor):
                assert value.dtype == b[key].dtype and torch.equal(value, b[key]), (i, key)
            else:
                assert value == b[key], (i, key)


def _moving(image: np.ndarray, t: int) -> np.ndarray:
    """``image`` with a bright bar at column ``t``: every frame of an episode differs, so a
    frame taken from the wrong time shows."""
    out = image.copy()
    out[:, (4 * t) % out.shape[1]] = 255
    return out


def _grow(root, episodes: int, moving: bool = False) -> None:
    """Append episodes the way a resumed recording does (LeRobotDataset.resume)."""
    ds = LeRobotDataset.resume(f"local/{root.name}", root=root)
    rng = np.random.default_rng(7)
    for e in range(episodes):
        image = toy_marker_image(e % 2, rng)
        for t in range(12):
            state = rng.normal(0, 5, 16).astype(np.float32)
            frame = _moving(image, t) if moving else image
            ds.add_frame({"observation.state": state, "action": state + 1.0, CAMERA: frame,
                          "task": VISION_TASK})  # fmt: skip
        ds.save_episode()
    ds.finalize()


@pytest.fixture(scope="module")
def vision(tmp_path_factory):
    register_all()
    root = tmp_path_factory.mktemp("cache") / "vision"
    make_toy_vision_dataset(root, episodes_per_target=2, n_frames=20, camera="palm")
    return root


@pytest.fixture(scope="module")
def vision_video(tmp_path_factory):
    """The camera stored as a video (LeRobot's default), its frames moving (``_moving``)."""
    register_all()
    root = tmp_path_factory.mktemp("cache") / "vision_video"
    ds = LeRobotDataset.create(
        repo_id="local/vision_video", fps=30, root=root, robot_type="dexhand_sim", features={
            "observation.state": {"dtype": "float32", "shape": (16,), "names": None},
            "action": {"dtype": "float32", "shape": (16,), "names": None},
            CAMERA: {"dtype": "video", "shape": (96, 128, 3),
                     "names": ["height", "width", "channels"]},
        }, use_videos=True,
    )  # fmt: skip
    ds.finalize()
    _grow(root, 3, moving=True)
    return root


@pytest.mark.parametrize("dataset", ["vision", "vision_video"])
def test_cached_samples_equal_decoded_ones_also_after_a_resumed_recording(dataset, request):
    vision = request.getfixturevalue(dataset)
    ds = _open(vision)
    assert bool(ds.meta.video_keys) == (dataset == "vision_video")
    plain = [ds[i] for i in range(len(ds))]
    with frame_cache.enabled():
        cached = [ds[i] for i in range(len(ds))]
    _assert_same(plain, cached)
    before = {p.parent.name for p in (vision / "cache").rglob("*.npy")}
    assert len(before) == 1 and frame_cache.cache_mb(vision) > 0
    _grow(vision, 2, moving=dataset == "vision_video")
    ds = _open(vision)  # the grown dataset: a new fingerprint, a new cache
    plain = [ds[i] for i in range(len(ds))]
    with frame_cache.enabled():
        cached = [ds[i] for i in range(len(ds))]
    _assert_same(plain, cached)
    assert len({p.parent.name for p in (vision / "cache").rglob("*.npy")} - before) == 1


def test_a_cache_that_ignored_the_datasets_change_is_caught(vision, tmp_path, monkeypatch):
    """Mutation check: a fingerprint that does not follow the dataset reuses a cache of other
    frames; the comparison above then fails."""
    root = tmp_path / "other"
    make_toy_vision_dataset(root, episodes_per_target=1, n_frames=20, camera="palm", seed=3)
    monkeypatch.setattr(frame_cache, "fingerprint", lambda r: "same")
    ds = _open(root)
    with frame_cache.enabled():
        ds[0]  # builds the cache of these frames under the constant name
    for p in (root / "cache").rglob("*.npy"):  # stand in another dataset's frames
        frames = np.load(p, mmap_mode="r+")
        frames[:] = 255 - frames
        frames.flush()
    plain = [ds[i] for i in range(len(ds))]
    with frame_cache.enabled():
        cached = [ds[i] for i in range(len(ds))]
    with pytest.raises(AssertionError):
        _assert_same(plain, cached)


def _losses(dataset, out, *flags: str) -> list[str]:
    cmd = [sys.executable, "-m", "dexhand", "train", "--dataset", str(dataset), "--steps", "12",
           "--output", str(out), *flags, "--", "--log_freq=1", "--policy.image_downsample=2",
           "--batch_size=16"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return re.findall(r"step:(\d+) .*? loss:([0-9.]+)", proc.stdout + proc.stderr)


def test_training_reads_the_same_losses_with_and_without_the_cache(vision, tmp_path):
    import shutil

    shutil.rmtree(vision / "cache", ignore_errors=True)
    cached = _losses(vision, tmp_path / "cached")
    assert frame_cache.cache_mb(vision) > 0  # dexhand train built and read the cache
    plain = _losses(vision, tmp_path / "plain", "--no-frame-cache")
    assert len(plain) == 12 and cached == plain


def test_the_wrapped_lerobot_method_is_still_there():
    import importlib
    import inspect

    module, name = frame_cache.PATCHED.split(":")
    owner, attr = name.split(".")
    method = getattr(importlib.import_module(module), owner).__dict__[attr]
    original = getattr(method, "__wrapped__", method)
    assert inspect.isfunction(original)
    assert list(inspect.signature(original).parameters) == ["self", "idx"]
