"""A simulated recording shared by worker processes and merged by lerobot-edit-dataset equals
the serial recording of the same episodes (dexhand/lerobot_ext/sharded_record.py)."""

from __future__ import annotations

import numpy as np
import pytest

from dexhand.errors import OptionError
from dexhand.lerobot_ext.commands.record import record
from dexhand.lerobot_ext.learning import stages
from dexhand.lerobot_ext.sharded_record import record_sharded, shard_ranges, shards_dir

TASK, TELEOP, CAMERA, EPISODE_S, SEED = "grasp_hold", "expert", "palm", 1.0, 40


def test_shard_ranges_cover_the_episodes_once_in_order():
    assert shard_ranges(7, 3) == [(0, 2), (2, 4), (4, 7)]
    assert shard_ranges(2, 4, first=5) == [(5, 6), (6, 7)]  # no empty shard
    with pytest.raises(OptionError):
        shard_ranges(0, 2)


def _load(root):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(f"local/{root.name}", root=root)
    rows = ds.hf_dataset.with_format("numpy")
    columns = {k: np.stack(rows[k]) for k in ds.hf_dataset.column_names if "images" not in k}
    images = np.stack([ds[i][f"observation.images.{CAMERA}"].numpy() for i in range(len(ds))])
    return ds.meta.total_episodes, columns, images


def test_sharded_recording_appended_to_a_dataset_equals_the_serial_recording(tmp_path):
    """Seven episodes serially, against one serial episode, then four in two shards, then two
    more in two shards (appended: the shards continue the scenes, and a merged dataset of
    shards of several episodes is merged again)."""
    serial, sharded = tmp_path / "serial", tmp_path / "sharded"
    stages.record_demos(serial, TASK, TELEOP, 7, CAMERA, EPISODE_S, SEED)
    stages.record_demos(sharded, TASK, TELEOP, 1, CAMERA, EPISODE_S, SEED)
    options = stages.record_options(TASK, TELEOP, CAMERA, EPISODE_S, SEED)
    record_sharded(record, sharded, TASK, 4, workers=2, **options)
    record_sharded(record, sharded, TASK, 2, workers=2, **options)

    n_a, cols_a, img_a = _load(serial)
    n_b, cols_b, img_b = _load(sharded)
    assert n_a == n_b == 7
    assert cols_a.keys() == cols_b.keys()
    for key in cols_a:  # actions, states, indices, timestamps: bit for bit
        assert np.array_equal(cols_a[key], cols_b[key]), key
    assert np.array_equal(img_a, img_b)  # every rendered frame
    # Each episode drew its own object: the shards did not replay one scene.
    starts = [img_a[cols_a["episode_index"] == e][0] for e in range(7)]
    assert all(not np.array_equal(starts[0], s) for s in starts[1:])
    assert not shards_dir(sharded).exists()  # merged, then cleaned up


def test_a_recording_with_a_person_at_a_camera_is_not_sharded(tmp_path):
    from dexhand.lerobot_ext.commands.record import record_in_shards

    with pytest.raises(OptionError, match="webcam:0"):
        record_in_shards(2, tmp_path / "d", "pinch_index", source="webcam:0", episodes=2)
    with pytest.raises(OptionError, match="did you mean grasp_hold"):  # before any shard starts
        record_in_shards(2, tmp_path / "d", "grasp_hodl", preset="sim_expert", episodes=2)
    assert not (tmp_path / "d").exists() and not shards_dir(tmp_path / "d").exists()


def _tiny(root, offset: float):
    """Two episodes with a video camera and a (21, 3) float feature (the gesture teleop's
    human keypoints): the layout lerobot 0.6.1's merge could not write back."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset.create(
        repo_id=f"local/{root.name}", fps=30, root=root, robot_type="dexhand_sim", features={
            "action": {"dtype": "float32", "shape": (16,), "names": None},
            "teleop.human_keypoints": {"dtype": "float32", "shape": (21, 3),
                                       "names": ["keypoint", "xyz"]},
            "observation.images.palm": {"dtype": "video", "shape": (32, 48, 3),
                                        "names": ["height", "width", "channels"]},
        }, use_videos=True,
    )  # fmt: skip
    rng = np.random.default_rng(int(offset))
    for _ in range(2):
        for _ in range(6):
            ds.add_frame({"action": rng.normal(size=16).astype(np.float32),
                          "teleop.human_keypoints": (offset + rng.normal(size=(21, 3))).astype(
                              np.float32),
                          "observation.images.palm": rng.integers(0, 255, (32, 48, 3), np.uint8),
                          "task": "Grasp the object."})  # fmt: skip
        ds.save_episode()
    ds.finalize()
    return ds


def test_datasets_with_videos_and_array_features_merge(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from dexhand.lerobot_ext.sharded_record import merge

    _tiny(tmp_path / "a", 0.0), _tiny(tmp_path / "b", 10.0)
    merge([tmp_path / "a", tmp_path / "b"], tmp_path / "ab")
    merged = LeRobotDataset("local/ab", root=tmp_path / "ab", video_backend="pyav")
    parts = [LeRobotDataset(f"local/{n}", root=tmp_path / n, video_backend="pyav") for n in "ab"]
    assert merged.meta.total_episodes == 4
    for key in ("action", "teleop.human_keypoints"):
        want = np.concatenate([np.stack(p.hf_dataset.with_format("numpy")[key]) for p in parts])
        assert np.array_equal(np.stack(merged.hf_dataset.with_format("numpy")[key]), want), key
    assert np.array_equal(merged[len(merged) - 1]["observation.images.palm"],
                          parts[1][len(parts[1]) - 1]["observation.images.palm"])  # fmt: skip


def test_the_wrapped_lerobot_function_is_still_there():
    import importlib
    import inspect

    from dexhand.lerobot_ext.sharded_record import PATCHED

    module, name = PATCHED.split(":")
    assert list(inspect.signature(getattr(importlib.import_module(module), name)).parameters) == [
        "df", "path"]  # fmt: skip
