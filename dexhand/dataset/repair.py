"""Check a dataset's files against its metadata and repair it to the last consistent episode.

A session killed mid-write (SIGKILL, power loss, or lerobot 0.6.1 without the durable patches)
can leave a data or ``meta/episodes`` file without its parquet footer, files of an episode whose
save never finished, ``info.json`` counting more (or fewer) episodes than the files hold, or a
``stats.json`` that missed the last episode. Resuming on such a dataset used to write an
inconsistent one (an index gap, wrong totals). :func:`inspect_dataset` finds the longest prefix
of episodes ``0..K-1`` whose metadata rows are readable and whose data rows (count and global
index range) and video files are all there; :func:`repair_dataset` rewrites the dataset to
exactly those episodes and says what it dropped. Only LeRobot's v3.0 on-disk format is read
(``meta/info.json``, ``meta/episodes/*/*.parquet``, the ``data_path``/``video_path`` templates).
"""

from __future__ import annotations

import json
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq

from dexhand.dataset.durable import PARTIAL, atomic_write_json, commit, partial_path
from dexhand.errors import DexHandUserError

INFO = Path("meta/info.json")
STATS = Path("meta/stats.json")
EPISODES_GLOB = "meta/episodes/*/*.parquet"
UNFINISHED = "no parquet footer: its write never finished"


class DatasetDamaged(DexHandUserError, RuntimeError):
    """The dataset cannot be repaired automatically (its ``info.json`` is unreadable).

    A user error (one line from the ``dexhand`` CLI, the file named); still a ``RuntimeError``.
    """


@dataclass
class Inspection:
    """What :func:`inspect_dataset` found: the consistent prefix and what lies beyond it."""

    root: Path
    info: dict[str, Any]
    kept: list[dict[str, Any]]  # metadata rows of episodes 0..K-1, in order
    dropped: list[str] = field(default_factory=list)  # why the episodes after K are not kept
    remove: list[Path] = field(default_factory=list)  # files beyond the prefix, or unfinished
    trim: list[Path] = field(default_factory=list)  # files holding kept and dropped rows
    notes: list[str] = field(default_factory=list)  # metadata that disagrees with the files

    @property
    def episodes(self) -> int:
        return len(self.kept)

    @property
    def frames(self) -> int:
        return int(sum(row["length"] for row in self.kept))

    @property
    def consistent(self) -> bool:
        return not (self.dropped or self.remove or self.trim or self.notes)


def _rel(root: Path, path: Path) -> str:
    return str(path.relative_to(root))


def _read(path: Path, columns: list[str] | None = None) -> Any:
    try:
        return pq.read_table(path, columns=columns)
    except Exception:  # noqa: BLE001 - pyarrow raises several types for a truncated file
        return None


def _video_keys(info: dict[str, Any]) -> list[str]:
    return [k for k, ft in info.get("features", {}).items() if ft.get("dtype") == "video"]


def _data_path(info: dict[str, Any], row: dict[str, Any]) -> Path:
    return Path(
        info["data_path"].format(
            chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]
        )
    )


def _video_path(info: dict[str, Any], row: dict[str, Any], key: str) -> Path:
    return Path(
        info["video_path"].format(
            video_key=key,
            chunk_index=row[f"videos/{key}/chunk_index"],
            file_index=row[f"videos/{key}/file_index"],
        )
    )


def _episode_rows(root: Path, found: Inspection) -> list[tuple[dict[str, Any], Path]]:
    rows = []
    for path in sorted(root.glob(EPISODES_GLOB)):
        table = _read(path)
        if table is None:
            found.remove.append(path)
            found.notes.append(f"{_rel(root, path)}: {UNFINISHED}")
            continue
        rows += [(row, path) for row in table.to_pylist()]
    return sorted(rows, key=lambda r: r[0]["episode_index"])


class _DataFiles:
    """The (episode_index, index) columns of each data file, read once."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self._cache: dict[Path, Any] = {}

    def columns(self, rel: Path) -> tuple[np.ndarray, np.ndarray] | None:
        if rel not in self._cache:
            path = self.root / rel
            table = _read(path, ["episode_index", "index"]) if path.is_file() else None
            self._cache[rel] = (
                None
                if table is None
                else (table["episode_index"].to_numpy(), table["index"].to_numpy())
            )
        return self._cache[rel]


def _check_episode(
    root: Path, info: dict[str, Any], row: dict[str, Any], k: int, start: int, data: _DataFiles
) -> str | None:
    """Why episode ``k`` (metadata ``row``) is not consistent, or None when it is."""
    if row["episode_index"] != k:
        return f"episode {k} has no metadata row (the next is {row['episode_index']})"
    if row["dataset_from_index"] != start or row["dataset_to_index"] != start + row["length"]:
        return f"episode {k}: frame range does not follow episode {k - 1}"
    rel = _data_path(info, row)
    cols = data.columns(rel)
    if cols is None:
        missing = not (root / rel).is_file()
        return f"episode {k}: {rel} " + ("is missing" if missing else f"has {UNFINISHED}")
    episode, index = cols
    mine = index[episode == k]
    expected = np.arange(start, start + row["length"])
    if mine.shape != expected.shape or not np.array_equal(np.sort(mine), expected):
        return f"episode {k}: {rel} holds {mine.size} of its {row['length']} frames"
    for key in _video_keys(info):
        video = _video_path(info, row, key)
        if not (root / video).is_file():
            return f"episode {k}: {video} is missing"
    return None


def _parquet_beyond(root: Path, pattern: str, keep: int, referenced: set[Path], found: Inspection):
    """Sort each parquet file under ``pattern`` into keep, trim or remove."""
    for path in sorted(root.glob(pattern)):
        if path in found.remove:
            continue
        table = _read(path, ["episode_index"])
        if table is None:
            found.remove.append(path)
            continue
        episodes = table["episode_index"].to_numpy()
        ours = episodes < keep
        if ours.all() and _rel(root, path) in {str(p) for p in referenced}:
            continue
        (found.trim if ours.any() else found.remove).append(path)


def _stats_count(root: Path) -> int | None:
    try:
        stats = json.loads((root / STATS).read_text())
        return int(np.asarray(stats["index"]["count"]).ravel()[0])
    except Exception:  # noqa: BLE001 - missing, truncated or foreign: recompute
        return None


def inspect_dataset(root: Path | str) -> Inspection:
    """The consistent prefix of the dataset at ``root`` and everything that disagrees with it."""
    root = Path(root)
    try:
        info = json.loads((root / INFO).read_text())
    except (OSError, ValueError) as err:
        raise DatasetDamaged(
            f"{root / INFO}: unreadable ({err}); cannot repair it: restore the file from a "
            f"backup, or move {root} away and record again (or record under another --dataset)"
        ) from err
    found = Inspection(root, info, kept=[])
    rows = _episode_rows(root, found)
    data, start = _DataFiles(root), 0
    for k, (row, _) in enumerate(rows):
        why = _check_episode(root, info, row, k, start, data)
        if why is not None:
            later = sorted({r["episode_index"] for r, _ in rows[k:]})
            found.dropped.append(f"{why}; dropped episodes {later}")
            break
        found.kept.append(row)
        start += row["length"]
    keep = found.episodes
    data_files = {_data_path(info, row) for row in found.kept}
    meta_files = {Path(_rel(root, path)) for row, path in rows[:keep]}
    _parquet_beyond(root, "data/*/*.parquet", keep, data_files, found)
    _parquet_beyond(root, EPISODES_GLOB, keep, meta_files, found)
    videos = {_video_path(info, row, key) for row in found.kept for key in _video_keys(info)}
    for path in sorted(root.glob("videos/**/*.mp4")):
        if Path(_rel(root, path)) not in videos:
            found.remove.append(path)
    found.remove += sorted(p for p in root.rglob(f"*{PARTIAL}") if p.is_file())
    found.remove += sorted(p for p in root.glob("tmp*") if p.is_dir())  # video encoding scratch
    for path in sorted(root.glob("images/*/episode-*")):
        if path.is_dir() and int(path.name.rpartition("-")[2] or 0) >= keep:
            found.remove.append(path)
    if info.get("total_episodes") != keep or info.get("total_frames") != found.frames:
        found.notes.append(
            f"info.json counted {info.get('total_episodes')} episodes / "
            f"{info.get('total_frames')} frames; the files hold {keep} / {found.frames}"
        )
    if keep and _stats_count(root) != found.frames:
        found.notes.append("stats.json does not cover exactly the saved frames")
    found.remove = list(dict.fromkeys(found.remove))
    return found


def _trim(path: Path, keep: int) -> None:
    table = pq.read_table(path)
    table = table.filter(pc.less(table["episode_index"], keep))
    tmp = partial_path(path)
    pq.write_table(table, tmp, compression="snappy")
    commit(tmp, path)


def _stats_of(rows: list[dict[str, Any]]) -> dict[str, dict[str, np.ndarray]]:
    from lerobot.datasets.compute_stats import aggregate_stats

    per_episode = []
    for row in rows:
        stats: dict[str, dict[str, np.ndarray]] = {}
        for key, value in row.items():
            if key.startswith("stats/") and value is not None:
                feature, _, stat = key[len("stats/") :].rpartition("/")
                stats.setdefault(feature, {})[stat] = np.asarray(value)
        per_episode.append(stats)
    return aggregate_stats(per_episode)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def repair_dataset(root: Path | str, announce: bool = True) -> Inspection:
    """Rewrite the dataset at ``root`` to its consistent prefix; a consistent one is untouched.

    Order: files beyond the prefix go first, stats next, ``info.json`` last, so a repair that is
    itself interrupted leaves a dataset the next repair finishes. Returns the inspection made
    before repairing; with ``announce`` the repair is reported on stderr.
    """
    found = inspect_dataset(root)
    if found.consistent:
        return found
    root, keep = found.root, found.episodes
    for path in found.trim:
        _trim(path, keep)
    for path in found.remove:
        shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
    if keep:
        atomic_write_json(_jsonable(_stats_of(found.kept)), root / STATS)
    else:
        (root / STATS).unlink(missing_ok=True)
    info = dict(found.info)
    info.update(total_episodes=keep, total_frames=found.frames, splits={"train": f"0:{keep}"})
    tasks = _read(root / "meta/tasks.parquet")
    if tasks is not None:
        info["total_tasks"] = tasks.num_rows
    atomic_write_json(info, root / INFO)
    if announce:
        print(describe(found), file=sys.stderr, flush=True)
    return found


def describe(found: Inspection) -> str:
    """One paragraph: what the repair kept, what it dropped and which files it changed."""
    lines = [
        f"dexhand: {found.root} was left inconsistent by an interrupted session; repaired to "
        f"its last consistent episode: kept {found.episodes} episodes ({found.frames} frames)"
    ]
    lines += [f"  - {text}" for text in found.dropped + found.notes]
    changed = [f"removed {_rel(found.root, p)}" for p in found.remove]
    changed += [f"rewrote {_rel(found.root, p)} without the dropped episodes" for p in found.trim]
    lines += [f"  - {text}" for text in changed]
    return "\n".join(lines)
