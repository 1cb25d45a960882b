"""Camera frames decoded once: a uint8 cache beside a dataset that lerobot-train reads from.

Why: a training step from images is bound by the loader. Of lerobot 0.6.1's ~1.5 ms per
sample of a 96x128 image dataset, about two thirds go to decoding the PNG frame and turning
it into a float tensor, one sample at a time, every epoch (benchmarks/bench_learning_loop.py).

What: the first time a dataset is trained on, every frame of each camera is decoded once into
``<root>/cache/frames-<fingerprint>-<rows>/<camera>.npy`` (uint8, (frames, 3, H, W), memory-mapped).
While :func:`enabled` is active, lerobot's reader takes each sample's frames from there, as
uint8, and lerobot-train turns the whole batch into floats at once (its loop divides uint8
camera batches by 255: the same operation, so the same values, as the per-sample
conversion). Everything else of the sample is lerobot's own code on the frame-less row.

Videos (LeRobot's default camera storage) are decoded once too, an episode at a time, by
lerobot's own decoder (``decode_video_frames``, the backend and tolerance of the reader, its
uint8 frames): the frames each sample would have decoded on its own. So training on a video
dataset reads the same memory-mapped uint8 frames as training on an image dataset, and the
decoding, which costs more per frame for a video than for a PNG, happens once.

The dataset stays the source of truth: the fingerprint covers ``meta/info.json`` and the
names, sizes and times of the data and video files, so a dataset that grows (a resumed
recording) or changes gets a new cache; delete ``cache/`` any time. Samples whose frames
lerobot would transform or window (image transforms, delta timestamps on a camera) and depth
videos are read by lerobot as before.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch

# The lerobot internal the cache wraps (checked by tests/test_lerobot_compat.py).
PATCHED = "lerobot.datasets.dataset_reader:DatasetReader.get_item"
# On inside enabled(), or in every process with DEXHAND_FRAME_CACHE=1 (native lerobot-train).
_STATE = {"enabled": os.environ.get("DEXHAND_FRAME_CACHE", "") not in ("", "0")}
_CACHE = "_dexhand_frame_cache"


def fingerprint(root: Path) -> str:
    """A digest of what the dataset holds: its info.json and its data files' names, sizes and
    modification times."""
    h = hashlib.sha256((root / "meta" / "info.json").read_bytes())
    files = [*(root / "data").rglob("*.parquet"), *(root / "videos").rglob("*.mp4")]
    for p in sorted(files):
        st = p.stat()
        h.update(f"{p.relative_to(root)}:{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()[:16]


def _folder(root: Path, table: Any) -> Path:
    """The cache folder of this dataset's content and of the rows the table holds (a reader
    loads a subset of the episodes when asked to)."""
    rows = np.asarray(table.select_columns(["index"]).with_format("numpy")["index"])
    selection = hashlib.sha256(rows.astype(np.int64).tobytes()).hexdigest()[:8]
    return root / "cache" / f"frames-{fingerprint(root)}-{selection}"


def build(root: Path, table: Any, keys: list[str], videos: Any = None) -> dict[str, np.ndarray]:
    """The cache of ``keys`` for the loaded table (built if missing): uint8 (N, 3, H, W).
    ``videos``: the dataset reader, for keys stored as videos (decoded with its settings)."""
    folder = _folder(root, table)
    frames: dict[str, np.ndarray] = {}
    for key in keys:
        path = folder / f"{key}.npy"
        if not path.is_file():
            folder.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")  # loader workers build side by side
            if videos is not None and key in videos._meta.video_keys:
                _write_video(tmp, table, key, videos)
            else:
                _write_images(tmp, table, key)
            tmp.replace(path)
        frames[key] = np.load(path, mmap_mode="r")
    return frames


def _write_images(path: Path, table: Any, key: str) -> None:
    """Every row's image of ``key`` (PNG in the parquet), decoded, into ``path``."""
    raw = table.select_columns([key]).with_format(None)
    first = np.asarray(raw[0][key].convert("RGB"))
    out = np.lib.format.open_memmap(path, "w+", np.uint8, (len(raw), 3, *first.shape[:2]))
    for i, row in enumerate(raw):
        out[i] = np.asarray(row[key].convert("RGB")).transpose(2, 0, 1)
    out.flush()


def _write_video(path: Path, table: Any, key: str, reader: Any) -> None:
    """Every row's frame of video ``key`` into ``path``: per episode, one call of lerobot's
    decoder for all the timestamps of its rows (what each sample would query alone)."""
    from lerobot.datasets.video_utils import decode_video_frames

    cols = table.select_columns(["episode_index", "timestamp"]).with_format("numpy")
    episode, stamp = np.asarray(cols["episode_index"]), np.asarray(cols["timestamp"], float)
    out = None
    for ep in dict.fromkeys(episode.tolist()):  # the table's episodes, in order
        rows = np.flatnonzero(episode == ep)
        meta = reader._meta.episodes[ep]
        start = meta[f"videos/{key}/from_timestamp"]
        video = reader.root / reader._meta.get_video_file_path(ep, key)
        decoded = decode_video_frames(video, [start + t for t in stamp[rows].tolist()],
                                      reader._tolerance_s, reader._video_backend,
                                      return_uint8=True).numpy()  # fmt: skip
        if out is None:
            out = np.lib.format.open_memmap(
                path, "w+", np.uint8, (len(episode), *decoded.shape[1:])
            )
        out[rows] = decoded
    out.flush()


class _TaskName:
    """One row of the tasks table as ``get_item`` reads it: its ``name``."""

    def __init__(self, name: str) -> None:
        self.name = name


class _MetaView:
    """Dataset metadata whose ``episodes`` and ``tasks`` are plain lists; everything else is
    the metadata's (a pandas or datasets row per sample costs more than the rest of it)."""

    def __init__(self, meta: Any, episodes: list[dict]) -> None:
        self.meta, self.episodes = meta, episodes
        self.video_keys: list[str] = []  # the cached rows carry the frames: nothing to decode
        # get_item reads ``tasks.iloc[task_index].name``: the same, from a list
        self.tasks = _TaskNames([_TaskName(name) for name in meta.tasks.index])

    def __getattr__(self, name: str) -> Any:
        return getattr(self.meta, name)


class _TaskNames:
    """The tasks table reduced to ``iloc[i]``."""

    def __init__(self, rows: list[_TaskName]) -> None:
        self.iloc = rows


class _FramelessRows:
    """Stands in for the reader's table in :func:`get_item`: a row without its frames, the
    frames from the cache (uint8 CHW tensors)."""

    def __init__(self, table: Any, frames: dict[str, np.ndarray]) -> None:
        self.source_table = table  # what fast_columns reads whole columns from
        rest = table.select_columns([c for c in table.column_names if c not in frames])
        rest = rest.with_format("numpy")  # each column once, as the tensors lerobot makes
        self.columns = {c: torch.from_numpy(np.stack(rest[c])) for c in rest.column_names}
        self.frames = frames
        self._meta_view: _MetaView | None = None

    def meta_view(self, meta: Any) -> _MetaView:
        """The reader's metadata with its episodes as a list of plain rows (lerobot looks up
        one episode's bounds per sample; a row of its episodes table costs more than the rest
        of the sample)."""
        if self._meta_view is None or self._meta_view.meta is not meta:
            bounds = ("dataset_from_index", "dataset_to_index")
            table = meta.episodes.select_columns(list(bounds)).with_format(None)
            episodes = [{k: row[k] for k in bounds} for row in table]
            self._meta_view = _MetaView(meta, episodes)
        return self._meta_view

    def __getitem__(self, idx: int) -> dict:
        row = {key: column[idx] for key, column in self.columns.items()}  # views: collate copies
        for key, cache in self.frames.items():
            row[key] = torch.from_numpy(np.array(cache[idx]))  # a copy: the map is read-only
        return row


def _rows(reader: Any) -> _FramelessRows | None:
    """The frame-less rows of the reader's loaded table, or None where lerobot must read."""
    cached = reader.__dict__.get(_CACHE)
    table, transforms = reader.hf_dataset, reader._image_transforms
    if cached is not None and cached[0] is table and cached[1] is transforms:
        return cached[2]  # the decision for this table and these transforms
    meta = reader._meta
    keys = [k for k in (*meta.image_keys, *meta.video_keys) if k not in meta.depth_keys]
    windowed = set(reader.delta_indices or {}) & set(keys)
    depth = set(meta.depth_keys) & set(meta.video_keys)
    # a new table (load, resume) or new transforms: a new decision (and cache)
    if not keys or depth or windowed or transforms is not None:
        rows = None
    else:
        rows = _FramelessRows(table, build(Path(meta.root), table, keys, reader))
    reader.__dict__[_CACHE] = (table, transforms, rows)
    return rows


@contextmanager
def enabled() -> Iterator[None]:
    """Inside, lerobot's dataset reader takes camera frames from the cache."""
    install()
    saved = _STATE["enabled"]
    _STATE["enabled"] = True
    try:
        yield
    finally:
        _STATE["enabled"] = saved


def install() -> None:
    """Wrap ``DatasetReader.get_item`` (idempotent); it reads the cache only inside
    :func:`enabled`."""
    from lerobot.datasets.dataset_reader import DatasetReader

    original = DatasetReader.get_item
    if getattr(original, "_dexhand_frame_cache", False):
        return

    def get_item(self: Any, idx: int) -> dict:
        rows = _rows(self) if _STATE["enabled"] else None
        if rows is None:
            return original(self, idx)
        table, meta = self.hf_dataset, self._meta
        self.hf_dataset = rows  # get_item reads this sample's row from it, nothing else
        self._meta = rows.meta_view(meta)  # and each episode's bounds from a list
        try:
            return original(self, idx)
        finally:
            self.hf_dataset, self._meta = table, meta

    get_item._dexhand_frame_cache = True  # type: ignore[attr-defined]
    DatasetReader.get_item = get_item


def cache_mb(root: Path) -> float:
    """The size of every frame cache of a dataset (MB)."""
    return round(sum(p.stat().st_size for p in (root / "cache").rglob("*.npy")) / 1e6, 1)
