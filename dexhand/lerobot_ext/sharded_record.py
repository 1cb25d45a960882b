"""A simulated recording sharded over worker processes, merged by LeRobot's own merge.

``dexhand record --workers N`` (and the learning benchmark) split the episodes of a
``dexhand_sim`` recording into ``N`` contiguous ranges. Shard ``k`` records its range into
``<root>.shards/<k>`` in its own process, on simulated time (:mod:`.sim_clock`), with
``robot.first_episode`` at the range's start: its scenes (seed ``scene_seed`` + episode
index) and the people who teleoperate them (the scene operator draws one per episode index)
are those of the serial recording. The shards are then merged in order by
``lerobot-edit-dataset --operation.type merge`` into a new folder, which replaces ``root``
only when complete; so the merged dataset equals the serial recording of the same episodes
(same frames, actions and images; tests/lerobot_ext/test_sharded_record.py).

Several machines: run one shard per machine (``dexhand record --first-episode A --episodes
N`` gives the range), copy the shard folders to one place and merge them the same way
(:func:`merge`).

A failed shard stops the merge and is named, with its log; the shards that finished stay
under ``<root>.shards`` and ``root`` is untouched.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import time
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from dexhand.errors import OptionError
from dexhand.lerobot_ext.commands import pipeline_common as common

POLL_S = 1.0  # how often the progress bar reads the shards' saved episode counts


def shard_ranges(episodes: int, workers: int, first: int = 0) -> list[tuple[int, int]]:
    """Contiguous ``[start, stop)`` episode ranges, as equal as can be, one per worker (fewer
    when there are fewer episodes than workers)."""
    if episodes < 1 or workers < 1:
        raise OptionError(f"need at least one episode and one worker (got {episodes}, {workers})")
    workers = min(workers, episodes)
    bounds = [first + episodes * k // workers for k in range(workers + 1)]
    return list(zip(bounds[:-1], bounds[1:], strict=True))


def shards_dir(root: Path) -> Path:
    return root.with_name(root.name + ".shards")


# What records one shard: ``record(root, task, resume=..., extra=..., **options)``, a
# module-level function (a spawned worker receives it by reference): commands.record.record.
Recorder = Callable[..., Path]


def _record_shard(
    record: Recorder, root: str, task: str, start: int, fps: int, kwargs: dict[str, Any],
    log: str,
) -> None:  # fmt: skip
    """One worker: record episodes ``start ..`` into ``root`` on simulated time, output to
    ``log`` (the parent shows one progress bar for all shards)."""
    import contextlib
    import sys

    from dexhand.lerobot_ext.sim_clock import sim_time

    with open(log, "w") as out, contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        sys.stderr = out  # logging handlers created from here on write to the log too
        os.dup2(out.fileno(), 1)  # and what C libraries print (libav's muxer notes)
        os.dup2(out.fileno(), 2)
        try:
            extra = [*(kwargs.pop("extra", None) or []), f"--robot.first_episode={start}"]
            with sim_time(fps):
                record(root, task, resume=False, extra=extra, **kwargs)
        except BaseException:
            traceback.print_exc(file=out)
            raise


def record_sharded(
    record: Recorder, dataset: str | Path, task: str, episodes: int, workers: int, **kwargs: Any
) -> Path:
    """Record ``episodes`` into ``dataset`` with ``workers`` processes running ``record``, then
    merge (module docstring); an existing dataset gets the new episodes appended, its scenes
    continued. ``kwargs``: ``record``'s options."""
    from tqdm import tqdm

    repo_id, root = common.resolve_dataset(dataset)
    have = common.episode_count(root) if common.dataset_exists(root) else 0
    ranges = shard_ranges(episodes, workers, first=have)
    preset = common.load_preset("record", kwargs.get("preset", "sim"))
    fps = int(kwargs.get("fps") or preset.get("dataset.fps", 30))
    if preset.get("robot.type") != "dexhand_sim":
        raise OptionError("--workers shards a simulated recording (robot.type dexhand_sim) only")
    work = shards_dir(root)
    if work.exists():
        raise OptionError(
            f"{work} exists (shards of an earlier run that did not merge): merge them with "
            f"dexhand.lerobot_ext.sharded_record.merge, or delete the folder"
        )
    work.mkdir(parents=True)
    start = time.perf_counter()
    ctx = mp.get_context("spawn")  # a fresh interpreter per shard: no forked MuJoCo/torch state
    jobs = []
    for k, (a, b) in enumerate(ranges):
        shard = dict(kwargs, episodes=b - a)
        args = (record, str(work / str(k)), task, a, fps, shard, str(work / f"{k}.log"))
        proc = ctx.Process(target=_record_shard, args=args, name=f"shard-{k}")
        proc.start()
        jobs.append(proc)
    with tqdm(total=episodes, desc=f"recording ({len(jobs)} shards)", unit="episode") as bar:
        try:
            while any(p.is_alive() for p in jobs):
                time.sleep(POLL_S)
                bar.update(_saved(work, len(jobs)) - bar.n)
        except KeyboardInterrupt:  # each shard finalises what it saved (lerobot's SIGINT path)
            for p in jobs:
                p.join()
            raise
        bar.update(_saved(work, len(jobs)) - bar.n)
    failed = [k for k, p in enumerate(jobs) if p.exitcode != 0]
    if failed:
        logs = ", ".join(str(work / f"{k}.log") for k in failed)
        raise RuntimeError(f"shards {failed} failed (see {logs}); {root} is unchanged")
    recorded_s = time.perf_counter() - start
    sources = ([root] if have else []) + [work / str(k) for k in range(len(jobs))]
    merge(sources, root, repo_id)
    shutil.rmtree(work)
    print(f"{episodes} episodes in {len(jobs)} shards: recorded in {recorded_s:.0f} s, merged in "
          f"{time.perf_counter() - start - recorded_s:.0f} s into {root}")  # fmt: skip
    return root


def _saved(work: Path, shards: int) -> int:
    return sum(common.episode_count(work / str(k)) for k in range(shards))


def point_episode_rows_at_their_files(root: Path) -> int:
    """Set each ``meta/episodes`` row's ``meta/episodes/{chunk,file}_index`` to the file that
    holds it; returns the rows changed.

    lerobot 0.6.1's merge writes the episodes metadata of all sources into one file but keeps
    the sources' file indices (plus an offset), so a merged dataset made of datasets with
    several metadata files (ours: one per episode, see dexhand/dataset/durable.py) names files
    that do not exist. Loading reads every file and does not notice; merging it again does
    (FileNotFoundError; upstream: huggingface/lerobot#2264, #2861)."""
    import pandas as pd

    changed = 0
    for path in sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet")):
        chunk, file = int(path.parent.name.split("-")[1]), int(path.stem.split("-")[1])
        df = pd.read_parquet(path)
        wrong = (df["meta/episodes/chunk_index"] != chunk) | (
            df["meta/episodes/file_index"] != file
        )
        if wrong.any():
            df["meta/episodes/chunk_index"], df["meta/episodes/file_index"] = chunk, file
            df.to_parquet(path)
            changed += int(wrong.sum())
    return changed


# The lerobot internal the merge wraps (checked by tests/lerobot_ext/test_sharded_record.py).
PATCHED = "lerobot.datasets.aggregate:to_parquet_one_row_group_per_episode"


@contextmanager
def _array_columns_written_by_datasets(source: Path) -> Iterator[None]:
    """Inside, lerobot's merge writes a data file whose table has a multi-dimensional array
    column (the gesture teleoperator's (21, 3) human keypoints) through ``datasets`` with the
    dataset's features, as its recorder does. Why: lerobot 0.6.1 reads such a file with pandas
    (an extension dtype of ``datasets``) and writes it back with ``pa.Table.from_pandas``,
    which raises ArrowTypeError "Did not pass numpy.dtype object" for that dtype: a dataset
    with the keypoints and videos could not be merged."""
    import lerobot.datasets.aggregate as aggregate
    from lerobot.datasets.feature_utils import get_hf_features_from_features
    from lerobot.datasets.io_utils import write_table_one_row_group_per_episode

    import datasets

    info = json.loads((source / "meta" / "info.json").read_text())
    spec = {k: {**v, "shape": tuple(v["shape"])} for k, v in info["features"].items()}
    features = get_hf_features_from_features(spec)  # shape (1,): a scalar, as lerobot loads it
    original = aggregate.to_parquet_one_row_group_per_episode

    def write(df: Any, path: Path) -> None:
        if all(isinstance(dtype, np.dtype) for dtype in df.dtypes):
            return original(df, path)
        columns = {c: df[c].tolist() if isinstance(df[c].dtype, np.dtype) else
                   [np.stack(v).tolist() for v in df[c]] for c in df.columns}  # fmt: skip
        table = datasets.Dataset.from_dict(columns, features=features).with_format("arrow")[:]
        write_table_one_row_group_per_episode(table, path)

    aggregate.to_parquet_one_row_group_per_episode = write
    try:
        yield
    finally:
        aggregate.to_parquet_one_row_group_per_episode = original


def merge(sources: list[Path], root: Path, repo_id: str | None = None) -> Path:
    """Merge datasets ``sources`` (in this order) into ``root`` with lerobot-edit-dataset's
    merge; written beside ``root`` first, so ``root`` (which may be one of the sources) is
    replaced only by a complete dataset."""
    root = Path(root)
    repo_id = repo_id or f"local/{root.name}"
    staged = root.with_name(root.name + ".merged")
    if staged.exists():
        shutil.rmtree(staged)
    ids = [f"local/{Path(s).name}" for s in sources]
    with _array_columns_written_by_datasets(Path(sources[0])):
        common.run_lerobot(
            "edit-dataset",
            [
                f"--new_repo_id={repo_id}",
                f"--new_root={staged}",
                "--operation.type=merge",
                "--operation.concatenate_data=false",
                f"--operation.repo_ids={common.cli_value(ids)}",
                f"--operation.roots={common.cli_value([str(s) for s in sources])}",
            ],
        )
    point_episode_rows_at_their_files(staged)
    if root.exists():
        old = root.with_name(root.name + ".before-merge")
        root.rename(old)
        staged.rename(root)
        shutil.rmtree(old)
    else:
        staged.rename(root)
    return root
