"""The durable writer and the repair, in-process: per-episode files, atomic metadata, repair rules.

tests/dataset/test_durability.py kills real recording sessions; these check the pieces on toy
datasets
(2 float features, a few frames per episode) written by lerobot's own LeRobotDataset.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from pipeline_fixtures import require_lerobot_datasets

require_lerobot_datasets()

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

from dexhand import lerobot_compat as compat  # noqa: E402
from dexhand.dataset import durable  # noqa: E402
from dexhand.dataset.repair import inspect_dataset, repair_dataset  # noqa: E402


def _load(root: Path) -> LeRobotDataset:
    return LeRobotDataset(f"local/{root.name}", root=root)


def _toy(root: Path, episodes: int, start: int = 0) -> None:
    feature = {"dtype": "float32", "shape": (2,), "names": ["a", "b"]}
    if (root / "meta" / "info.json").exists():
        ds = LeRobotDataset.resume(f"local/{root.name}", root=root)
    else:
        features = {"observation.state": feature, "action": dict(feature)}
        ds = LeRobotDataset.create(f"local/{root.name}", 30, features, root=root, use_videos=False)
    for e in range(start, start + episodes):
        for i in range(4 + e):
            value = np.array([e, i], dtype=np.float32)
            ds.add_frame({"observation.state": value, "action": value, "task": "toy"})
        ds.save_episode()
    ds.finalize()


def test_resume_repairs_what_unpatched_lerobot_left_and_says_what_it_dropped(tmp_path, capsys):
    """lerobot 0.6.1 killed mid-session leaves a footerless data file, no meta/episodes rows and
    info.json counting the session's episodes: resume keeps the 3 earlier episodes, names what
    it dropped, and the next episode continues at index 3 without an index gap."""
    compat.install_durable_recording()
    root = tmp_path / "broken"
    _toy(root, 3)
    whole = next(root.glob("data/*/*.parquet")).read_bytes()
    footerless = root / "data" / "chunk-000" / "file-009.parquet"
    footerless.write_bytes(whole[: len(whole) // 2])  # what an open ParquetWriter leaves
    info = json.loads((root / "meta" / "info.json").read_text())
    info.update(total_episodes=5, total_frames=info["total_frames"] + 9)
    (root / "meta" / "info.json").write_text(json.dumps(info))
    found = inspect_dataset(root)
    assert found.episodes == 3 and not found.consistent and footerless in found.remove
    capsys.readouterr()
    _toy(root, 1, start=3)  # LeRobotDataset.resume repairs first
    err = capsys.readouterr().err
    assert "kept 3 episodes (15 frames)" in err and "file-009.parquet" in err
    assert "info.json counted 5 episodes" in err
    ds = _load(root)
    assert ds.num_episodes == 4 and list(ds.meta.episodes["length"]) == [4, 5, 6, 7]
    np.testing.assert_array_equal(np.asarray(ds.hf_dataset["index"]), np.arange(22))
    assert inspect_dataset(root).consistent and not footerless.exists()


def test_a_session_stopped_before_its_first_save_can_be_resumed(tmp_path):
    """A fresh session killed before any save leaves info.json and no episode: consistent, and
    the next session appends episode 0."""
    compat.install_durable_recording()
    root = tmp_path / "stub"
    _toy(root, 0)
    assert inspect_dataset(root).consistent and inspect_dataset(root).episodes == 0
    _toy(root, 2)
    assert list(_load(root).meta.episodes["length"]) == [4, 5]


def test_repair_drops_from_the_first_episode_whose_data_is_missing(tmp_path, capsys):
    compat.install_durable_recording()
    root = tmp_path / "hole"
    _toy(root, 3)
    (root / "data" / "chunk-000" / "file-001.parquet").unlink()
    found = repair_dataset(root)
    assert found.episodes == 1
    assert "episode 1: data/chunk-000/file-001.parquet is missing" in capsys.readouterr().err
    ds = _load(root)
    assert ds.num_episodes == 1 and ds.num_frames == 4 and inspect_dataset(root).consistent
    stats = json.loads((root / "meta" / "stats.json").read_text())
    assert stats["index"]["count"] == [4] and stats["action"]["max"] == [0.0, 3.0]


def test_atomic_json_keeps_the_old_file_when_writing_fails(tmp_path):
    """info.json is replaced whole or not at all (lerobot's write_json truncates it first)."""
    compat.install_durable_recording()
    from lerobot.datasets import io_utils

    path = tmp_path / "info.json"
    io_utils.write_json({"total_episodes": 3}, path)
    with pytest.raises(TypeError):
        io_utils.write_json({"total_episodes": 4, "bad": object()}, path)
    assert json.loads(path.read_text()) == {"total_episodes": 3}
    assert [p.name for p in tmp_path.iterdir()] == ["info.json"]


def test_repair_leaves_a_consistent_dataset_untouched(tmp_path):
    compat.install_durable_recording()
    root = tmp_path / "fine"
    _toy(root, 2)
    mtimes = {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}
    assert repair_dataset(root).consistent
    assert {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()} == mtimes


def test_each_saved_episode_has_its_own_complete_files_before_finalize(tmp_path):
    """Without finalize (as after a SIGKILL) the saved episodes load: data and meta/episodes are
    one closed parquet file per episode, info.json keeps lerobot's file-size setting."""
    compat.install_durable_recording()
    root = tmp_path / "open"
    feature = {"dtype": "float32", "shape": (2,), "names": ["a", "b"]}
    features = {"observation.state": feature, "action": dict(feature)}
    ds = LeRobotDataset.create("local/open", 30, features, root=root, use_videos=False)
    for e in range(3):
        for i in range(5):
            value = np.array([e, i], dtype=np.float32)
            ds.add_frame({"observation.state": value, "action": value, "task": "toy"})
        ds.save_episode()
    assert len(list(root.glob("data/*/*.parquet"))) == 3
    assert len(list(root.glob("meta/episodes/*/*.parquet"))) == 3
    assert not list(root.rglob("*.partial"))
    loaded = _load(root)  # the writer is still open: nothing was finalised
    assert loaded.num_episodes == 3 and loaded.num_frames == 15
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["data_files_size_in_mb"] == 100  # lerobot's default, unchanged on disk
    ds.finalize()
    shutil.rmtree(root)


def test_install_patches_every_listed_target_once():
    """A second install changes nothing. (Checked by identity: functools.wraps copies the
    marker of a patch below onto another patch of the same target, e.g. the teleop-recording
    wrapper of make_teleoperator_from_config, so markers down the chain do not count layers.)"""
    compat.install_durable_recording()
    first = {target: compat._lookup(target)[2] for target in compat.DURABLE_PATCHES}
    compat.install_durable_recording()
    for target in compat.DURABLE_PATCHES:
        value = compat._lookup(target)[2]
        if target.endswith(":pq"):
            assert isinstance(value, durable.DurableParquet), target
        elif target.endswith((":write_json", ":write_tasks")):
            assert value in (durable.atomic_write_json, durable.atomic_write_tasks), target
        elif not target.endswith(("close_writer", "_close_writer")):  # called, not wrapped
            func = getattr(value, "__func__", value)
            assert getattr(func, "__dexhand_durable__", False), target
            assert value is first[target], f"{target} wrapped again"


def test_a_resumed_synthetic_session_gets_a_new_seed():
    assert durable.continued_seed(7, 0) == 7  # a fresh recording stays reproducible
    seeds = {durable.continued_seed(7, k) for k in range(1, 50)}
    assert len(seeds) == 49 and 7 not in seeds
    assert durable.continued_seed(7, 3) == durable.continued_seed(7, 3)

    class Cfg:
        source, seed = "synthetic", 5

    cfg = Cfg()
    assert durable.continue_synthetic_stream(cfg, 4)
    assert cfg.source == f"synthetic:{durable.continued_seed(5, 4)}" == f"synthetic:{cfg.seed}"
    webcam = Cfg()
    webcam.source = "webcam:0"
    assert not durable.continue_synthetic_stream(webcam, 4) and webcam.source == "webcam:0"
