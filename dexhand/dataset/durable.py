"""Durable recordings: files that are complete on disk when written, and sessions that end cleanly.

LeRobot 0.6.1's dataset writer keeps the episode parquet and ``meta/episodes`` open until the
session finalises, so a killed recording loses every episode of the session (SPEC.md §5). The
patches in :mod:`dexhand.lerobot_compat` make each saved episode's files complete when the
episode is saved; this module holds what they use, independent of lerobot's internals:

- :class:`AtomicParquetWriter`, :func:`atomic_write_json`, :func:`atomic_write_tasks`: a file is
  written under ``<name>.partial``, synced and renamed into place, so a reader (or a power loss)
  sees the old file or the complete new one, never half of one;
- :func:`stop_on_signals`, :func:`saving`: SIGTERM and SIGHUP end a session the way Ctrl-C does,
  and none of them cuts an episode's save in half;
- :func:`continued_seed`: the seed of a resumed synthetic session, so resuming continues the
  stream instead of repeating it.

Checking and repairing a dataset left by a killed session is :mod:`dexhand.dataset.repair`.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
import pyarrow.parquet as pq

PARTIAL = ".partial"  # suffix of a file being written; never a name lerobot's loader reads
SESSION_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")  # Ctrl-C; timeout, systemd, docker stop; ssh


def fsync_dir(path: Path) -> None:
    """Make a rename in ``path`` durable (a power loss after it keeps the new name)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems refuse fsync on a directory: the rename still happened
    finally:
        os.close(fd)


def partial_path(path: Path | str) -> Path:
    path = Path(path)
    return path.with_name(path.name + PARTIAL)


def commit(partial: Path, final: Path) -> None:
    """Sync ``partial`` and rename it to ``final``: the one moment the new file appears."""
    with open(partial, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(partial, final)
    fsync_dir(final.parent)


def atomic_write_bytes(data: bytes, path: Path | str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = partial_path(path)
    tmp.write_bytes(data)
    commit(tmp, path)


def atomic_write_json(data: Any, fpath: Path | str) -> None:
    """lerobot's ``write_json`` (same arguments, same text), replacing the file atomically."""
    text = json.dumps(data, indent=4, ensure_ascii=False)
    atomic_write_bytes(text.encode("utf-8"), fpath)


def atomic_write_tasks(tasks: Any, local_dir: Path | str) -> None:
    """lerobot's ``write_tasks`` (``meta/tasks.parquet``), replacing the file atomically."""
    path = Path(local_dir) / "meta" / "tasks.parquet"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = partial_path(path)
    tasks.to_parquet(tmp)
    commit(tmp, path)


class AtomicParquetWriter(pq.ParquetWriter):
    """A ``pq.ParquetWriter`` whose file appears, complete with its footer, only on ``close()``.

    Why: until a parquet writer is closed its file has no footer and cannot be read; written
    under ``<name>.partial`` (which lerobot's ``*.parquet`` glob never picks up) it cannot
    break the dataset while it is open, and the rename on close is atomic.
    """

    def __init__(self, where: Any, schema: Any, *args: Any, **kwargs: Any) -> None:
        self.final_path = Path(where)
        super().__init__(str(partial_path(self.final_path)), schema, *args, **kwargs)

    def close(self) -> None:
        was_open = self.is_open
        super().close()
        if was_open:
            commit(partial_path(self.final_path), self.final_path)

    def discard(self) -> None:
        """Close without publishing: a write that failed half-way leaves no file behind."""
        if self.is_open:
            super().close()
        partial_path(self.final_path).unlink(missing_ok=True)


class DurableParquet:
    """``pyarrow.parquet`` as a lerobot dataset module sees it, with :class:`AtomicParquetWriter`.

    Replaces the module's ``pq`` name (see :mod:`dexhand.lerobot_compat`), so only the
    dataset writer's files change how they are written; every other name is pyarrow's own.
    """

    ParquetWriter = AtomicParquetWriter

    def __getattr__(self, name: str) -> Any:
        return getattr(pq, name)


# -- sessions ---------------------------------------------------------------------------------


class _SessionStop:
    """The session's signal handler: the first signal raises KeyboardInterrupt, repeats are ignored.

    Why: a second SIGTERM (systemd resends, a user presses Ctrl-C twice) must not interrupt
    the finalisation the first one started; every saved episode is already complete on disk,
    so finalising is short (SIGKILL stays the hard stop). A signal that arrives while an
    episode is being saved takes effect when that save has finished (:func:`saving`), so the
    episode is kept whole instead of half-written.
    """

    def __init__(self) -> None:
        self.fired = False
        self.saving = 0
        self.pending: str | None = None

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        if self.fired or self.pending:
            print(f"dexhand: {name} again: still finishing the recording", file=sys.stderr)
            return
        if self.saving:
            self.pending = name
            print(f"dexhand: {name}: finishing the episode being saved first", file=sys.stderr)
            return
        self.stop(name)

    def stop(self, name: str) -> None:
        self.fired = True
        print(
            f"dexhand: {name}: stopping the recording as Ctrl-C does (saved episodes are kept, "
            "the episode in progress is dropped)",
            file=sys.stderr,
            flush=True,
        )
        raise KeyboardInterrupt(name)


_session_stop: _SessionStop | None = None  # the handler of the session in progress, if any


@contextmanager
def stop_on_signals(names: tuple[str, ...] = SESSION_SIGNALS) -> Iterator[None]:
    """Inside, SIGINT, SIGTERM and SIGHUP all end the session as Ctrl-C does.

    A recording script already ends cleanly on KeyboardInterrupt (its ``finally`` finalises the
    dataset); termination signals otherwise kill the process on the spot. Only the main thread
    can install handlers; elsewhere this does nothing. The previous handlers come back after.
    """
    global _session_stop
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handler, outer = _SessionStop(), _session_stop
    saved = {}
    for name in names:
        sig = getattr(signal, name, None)
        if sig is not None:
            saved[sig] = signal.signal(sig, handler)
    _session_stop = handler
    try:
        yield
    finally:
        for sig, previous in saved.items():
            signal.signal(sig, previous)
        _session_stop = outer


@contextmanager
def saving() -> Iterator[None]:
    """Inside, a session-ending signal waits until the block (one episode's save) is done."""
    handler = _session_stop
    if handler is None:
        yield
        return
    handler.saving += 1
    try:
        yield
    finally:
        handler.saving -= 1
    if not handler.saving and handler.pending and not handler.fired:
        handler.stop(handler.pending)


def continued_seed(base: int, episodes_before: int) -> int:
    """The synthetic-source seed of a session that starts after ``episodes_before`` episodes.

    A fresh dataset keeps ``base`` (so a recording is reproducible from its seed); a resumed one
    gets a seed drawn from ``(base, episodes_before)``, so its episodes are new ones instead of
    a replay of the first session's stream.
    """
    if episodes_before <= 0:
        return int(base)
    state = np.random.SeedSequence([int(base) % 2**32, int(episodes_before)]).generate_state(1)
    return int(state[0] % 2**31)


def continue_synthetic_stream(teleop_config: Any, episodes_before: int) -> bool:
    """Reseed a ``synthetic[:SEED]`` teleop source for a session resumed after N episodes.

    Returns True when the config was changed (a synthetic source on a non-empty dataset).
    """
    source = str(getattr(teleop_config, "source", "") or "").strip()
    kind, _, arg = source.partition(":")
    if kind.lower() != "synthetic" or episodes_before <= 0 or not hasattr(teleop_config, "seed"):
        return False
    base = int(arg) if arg.strip() else int(teleop_config.seed)
    seed = continued_seed(base, episodes_before)
    teleop_config.source = f"synthetic:{seed}"
    teleop_config.seed = seed
    print(
        f"dexhand: resuming after {episodes_before} episodes: synthetic source seed {base} -> "
        f"{seed} (new episodes, not a replay of the first session)",
        file=sys.stderr,
    )
    return True
