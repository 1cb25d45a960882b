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
    assert not (tmp_path / "d").exists() and not shards_dir(tmp_path / "d").exists()
