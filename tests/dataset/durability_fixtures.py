"""A recording server for the durability tests: one warm process forks each recording session.

Why: a recording process that starts from scratch spends ~10 s importing torch, lerobot and
MuJoCo on a 2-core machine; killing ten of them would cost minutes. The server imports once and
forks a child per session (``python tests/dataset/durability_fixtures.py``; one JSON request
per stdin
line, JSON events on stdout). The plugin registrations are *not* run in the server, so a native
``lerobot-record`` child gets the durability patches only through lerobot's plugin discovery.

Each child runs ``dexhand record`` or native ``lerobot-record`` on the virtual clock of
:mod:`pipeline_fixtures` and stops, announced by ``{"paused": pid}``, at a deterministic point:

- ``{"frame": N}``: after the N-th recorded frame of the session (mid-episode);
- ``{"stage": S, "save": n}``: inside the session's n-th episode save, where S is
  ``partial`` (the data file written but without its footer), ``data`` (the data file complete),
  ``meta`` (its ``meta/episodes`` file complete, ``info.json`` not yet), or ``info``
  (``info.json`` counts it, ``stats.json`` not yet).

There it waits until a signal ends it. After each save returns, the child appends what it
saved (episode index, frame count, a hash of the actions) to a journal: the test's reference of
"every episode saved before the kill". ``"unpatched": true`` runs lerobot without the
durability patches (the behaviour before them; save stages cannot be paused there).
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

STAGES = ("partial", "data", "meta", "info")


def actions_digest(actions: np.ndarray) -> str:
    """The journal's fingerprint of an episode: its action array, float32, row-major."""
    return hashlib.sha256(np.ascontiguousarray(actions, dtype=np.float32).tobytes()).hexdigest()


_events = sys.stdout  # the server's stdout: JSON events only (a child's own output goes to its log)


def emit(event: dict[str, Any]) -> None:
    _events.write(json.dumps(event) + "\n")
    _events.flush()


def _wait_for_a_signal() -> None:
    """Sleep until a signal handler raises, or defers a stop (the durable session's pending)."""
    from dexhand.dataset import durable

    emit({"paused": os.getpid()})
    while True:
        time.sleep(0.02)
        handler = durable._session_stop
        if handler is not None and handler.pending:
            return  # a stop deferred to the end of this save: let the save finish


def _kind(path: Path) -> str | None:
    """Which stage committing ``path`` ends: a data file, a meta/episodes file or info.json."""
    if path.name == "info.json":
        return "info"
    return {"data": "data", "episodes": "meta"}.get(path.parent.parent.name)


def _journal_saves(journal: Path, pause: dict[str, Any]) -> None:
    """Count this session's saves, journal each finished one, and pause in the chosen stage."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from dexhand.dataset import durable

    original_save = LeRobotDataset.save_episode
    saves = {"n": 0, "active": False}

    def save_episode(self: Any, *args: Any, **kwargs: Any) -> None:
        saves["n"] += 1
        buffer = self.writer.episode_buffer
        index, frames = int(buffer["episode_index"]), int(buffer["size"])
        digest = actions_digest(np.stack(buffer["action"]))
        before = self.meta.total_episodes
        saves["active"] = saves["n"] == pause.get("save")
        try:
            original_save(self, *args, **kwargs)
        finally:
            saves["active"] = False
            if self.meta.total_episodes > before:  # finished (a deferred stop raises after it)
                with journal.open("a") as f:
                    f.write(json.dumps({"episode": index, "frames": frames, "sha": digest}))
                    f.write("\n")
                    f.flush()
                    os.fsync(f.fileno())

    LeRobotDataset.save_episode = save_episode
    stage = pause.get("stage")
    if stage is None:
        return
    if stage not in STAGES:
        raise ValueError(f"unknown stage {stage!r}: {STAGES}")
    original_close, original_commit = durable.AtomicParquetWriter.close, durable.commit

    def close(self: Any) -> None:
        if saves["active"] and stage == "partial" and _kind(self.final_path) == "data":
            _wait_for_a_signal()  # the rows are in <file>.partial, the footer is not
        original_close(self)

    def commit(partial: Path, final: Path) -> None:
        original_commit(partial, final)
        if saves["active"] and _kind(final) == stage:
            _wait_for_a_signal()

    durable.AtomicParquetWriter.close = close
    durable.commit = commit


def _exit_like_python(rc: int | None) -> None:
    """End the child as the interpreter would: an escaped KeyboardInterrupt dies by SIGINT."""
    sys.stdout.flush()
    sys.stderr.flush()
    if rc is None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGINT)
    os._exit(int(rc or 0))


def _child(request: dict[str, Any]) -> None:
    import pipeline_fixtures

    global _events
    _events = os.fdopen(os.dup(1), "w", buffering=1)
    log = os.open(request["log"], os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    for fd in (1, 2):
        os.dup2(log, fd)
    sys.stdout = os.fdopen(1, "w", buffering=1)
    sys.stderr = os.fdopen(2, "w", buffering=1)
    pause = request.get("pause") or {}
    if request.get("unpatched"):  # lerobot as shipped, to measure what the patches change
        from dexhand import lerobot_compat as compat

        compat.install_durable_recording = lambda: None
    _journal_saves(Path(request["journal"]), pause)
    rc: int | None = 1
    try:
        with pipeline_fixtures.virtual_clock(request["fps"], pause.get("frame")) as clock:
            clock.on_pause = _wait_for_a_signal
            if request.get("native"):
                pipeline_fixtures.run_native("record", request["argv"])
                rc = 0
            else:
                from dexhand.lerobot_ext.cli import main

                rc = main(request["argv"])
    except KeyboardInterrupt:
        traceback.print_exc()
        rc = None
    except BaseException:  # noqa: BLE001 - reported in the log, the test reads the status
        traceback.print_exc()
        rc = 1
    _exit_like_python(rc)


def _status(status: int) -> int:
    """waitpid's status as subprocess reports it: exit code, or minus the signal."""
    return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)


def serve() -> None:
    """Import what a recording needs, then fork one child per request line."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")
    import lerobot.datasets.lerobot_dataset  # noqa: F401
    import lerobot.scripts.lerobot_record  # noqa: F401
    import pipeline_fixtures  # noqa: F401
    from lerobot.datasets import dataset_writer

    import dexhand.dataset.repair  # noqa: F401
    import dexhand.lerobot_ext.cli  # noqa: F401
    import dexhand.lerobot_ext.commands.record  # noqa: F401
    import dexhand.robots.sim.sim_robot  # noqa: F401
    import dexhand.teleop.gesture_teleop  # noqa: F401
    import dexhand.teleop.retarget.retargeter  # noqa: F401
    from dexhand.dataset.durable import DurableParquet

    emit({"ready": os.getpid(), "durable": isinstance(dataset_writer.pq, DurableParquet)})
    for line in sys.stdin:
        if not line.strip():
            continue
        request = json.loads(line)
        pid = os.fork()
        if pid == 0:
            try:
                _child(request)
            finally:
                os._exit(3)
        emit({"started": pid})
        _, status = os.waitpid(pid, 0)
        emit({"exited": pid, "status": _status(status)})


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # pipeline_fixtures
    serve()
