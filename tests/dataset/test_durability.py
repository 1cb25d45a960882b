"""Durable recordings: SIGKILL at any moment keeps every saved episode; SIGTERM acts as Ctrl-C.

Recording sessions run in children of one warm server (tests/dataset/durability_fixtures.py) on the
virtual clock of tests/pipeline_fixtures.py, so each kill lands at a chosen, reproducible point:
mid-episode or inside an episode's save. Episodes last EPISODE_S at FPS, i.e. exactly FRAMES
frames, with no camera. The reference of "saved" is the child's journal, written after each save
returned (episode index, frame count, hash of its actions).
"""

from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from durability_fixtures import STAGES, actions_digest
from pipeline_fixtures import dexhand_record_args, record_args, require_lerobot_datasets

require_lerobot_datasets()

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

from dexhand.dataset.repair import inspect_dataset  # noqa: E402

FPS = 30
EPISODE_S = 0.35  # ceil(0.35 * 30) = 11 frames; the end is half a frame away from a tick
FRAMES = 11
EPISODES = 3  # per killed session
KILL_SEED = 20240611
KILL_PLAN = ("frame",) * 3 + STAGES * 2  # 11 kills: 3 mid-episode, 8 inside a save
NATIVE_EVERY = 3  # every third session is native lerobot-record (its plugin discovery)
EXIT_ON_CTRL_C = 130  # `dexhand record` on KeyboardInterrupt (128 + SIGINT)
DIED_OF_SIGINT = -signal.SIGINT  # what Python does when a KeyboardInterrupt escapes main()
START_S = 240  # the server's imports on a loaded 2-core machine (measured ~15 s)
SESSION_S = 180


class Recorder:
    """The test's end of the fork server: start a session, wait for its pause, signal it."""

    def __init__(self, workdir: Path) -> None:
        fixtures = Path(__file__).with_name("durability_fixtures.py")
        env = dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
        self.log = workdir / "server.log"
        with self.log.open("wb") as err:
            self.proc = subprocess.Popen(
                [sys.executable, str(fixtures)],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=err,
                env=env,
            )
        self._buffer = b""
        self.ready = self.event(START_S)

    def event(self, timeout: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        with selectors.DefaultSelector() as sel:
            sel.register(self.proc.stdout, selectors.EVENT_READ)
            while b"\n" not in self._buffer:
                left = deadline - time.monotonic()
                assert left > 0, f"no event within {timeout} s: {self.log.read_text()[-2000:]}"
                if sel.select(timeout=min(left, 1.0)):
                    chunk = os.read(self.proc.stdout.fileno(), 4096)
                    assert chunk, f"server ended: {self.log.read_text()[-2000:]}"
                    self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        return json.loads(line)

    def session(
        self, argv: list[str], log: Path, journal: Path, pause: dict | None, sig: int | None, **kw
    ) -> int:
        """Run one session; at its pause send ``sig``; return its exit status (-N: signal N)."""
        request = dict(argv=argv, log=str(log), journal=str(journal), pause=pause, fps=FPS, **kw)
        self.proc.stdin.write((json.dumps(request) + "\n").encode())
        self.proc.stdin.flush()
        pid = self.event(60)["started"]
        event = self.event(SESSION_S)
        if pause is not None:
            assert event.get("paused") == pid, f"no pause: {event}; {log.read_text()[-3000:]}"
            os.kill(pid, sig)
            event = self.event(SESSION_S)
        assert event.get("exited") == pid, event
        return event["status"]

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.kill()  # the server holds no state; its interpreter shutdown takes seconds
        self.proc.wait()


@pytest.fixture(scope="module")
def recorder(tmp_path_factory):
    rec = Recorder(tmp_path_factory.mktemp("server"))
    yield rec
    rec.close()


def _dexhand(root: Path, episodes: int, seed: int = 7) -> list[str]:
    return dexhand_record_args(root, episodes, EPISODE_S, FPS, seed)


def _native(root: Path, episodes: int, seed: int = 7) -> list[str]:
    resume = (root / "meta" / "info.json").is_file()
    extra = {
        "resume": str(resume).lower(),
        "teleop.source": f"synthetic:{seed}",
        "teleop.retarget_options": "{max_time_ms: 10000}",
    }
    return record_args(root, "pinch_ring", episodes, EPISODE_S, **extra)


def _journal(path: Path) -> dict[int, dict[str, Any]]:
    entries = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
    by_episode = {e["episode"]: e for e in entries}
    assert len(by_episode) == len(entries), "an episode index was saved twice"
    return by_episode


def _load(root: Path) -> LeRobotDataset:
    return LeRobotDataset(f"local/{root.name}", root=root)


def _episodes(ds: LeRobotDataset) -> dict[int, np.ndarray]:
    ep = np.asarray(ds.hf_dataset["episode_index"])
    act = np.stack([np.asarray(a) for a in ds.hf_dataset["action"]])
    return {int(e): act[ep == e] for e in np.unique(ep)}


def _kill_plan() -> list[dict[str, Any]]:
    rng = np.random.default_rng(KILL_SEED)
    plan = []
    for kind in rng.permutation(np.array(KILL_PLAN, dtype=object)):
        if kind == "frame":
            plan.append({"frame": int(rng.integers(1, EPISODES * FRAMES))})
        else:
            plan.append({"stage": str(kind), "save": int(rng.integers(1, EPISODES + 1))})
    return plan


def test_sigkill_at_random_moments_keeps_every_saved_episode(recorder, tmp_path):
    """11 sessions on one dataset, each SIGKILLed at a seeded point (3 mid-episode, 8 inside a
    save: footerless data file, data file done, episode row done, info.json done); all but the
    first are resumed sessions, every third is native lerobot-record. After each kill the dataset
    loads as it is, with every journaled episode bit for bit; the next session repairs it to its
    last consistent episode and continues from there; a last session ends normally."""
    assert recorder.ready["durable"] is False  # native children get the patches from discovery
    root, journal = tmp_path / "killed", tmp_path / "journal.jsonl"
    plan, kept, reports = _kill_plan(), 0, []
    assert sum("stage" in p for p in plan) == 8 and len(plan) == 11
    for n, pause in enumerate([*plan, None]):
        native = n % NATIVE_EVERY == NATIVE_EVERY - 1
        argv = (_native if native else _dexhand)(root, 2 if pause is None else EPISODES)
        log = tmp_path / f"session{n}.log"
        before = _journal(journal)
        status = recorder.session(argv, log, journal, pause, signal.SIGKILL, native=native)
        saved = _journal(journal)
        new = sorted(set(saved) - set(before))
        assert new == list(range(kept, kept + len(new))), f"session {n} did not continue at {kept}"
        repaired = "repaired to its last consistent episode" in log.read_text()
        assert repaired == (n > 0 and "stage" in plan[n - 1]), log.read_text()[-3000:]
        if pause is None:
            assert status == 0, log.read_text()[-3000:]
            break
        assert status == -signal.SIGKILL
        stage = pause.get("stage", "frame")
        # episodes before the session (an earlier in-flight one adopted) + those it saved
        in_info = kept + len(new) + (stage == "info")  # info.json already counts the episode
        on_disk = kept + len(new) + (stage in ("meta", "info"))  # its files are all complete
        if in_info:
            ds = _load(root)  # as the kill left it, no repair
            assert ds.num_episodes == in_info
            assert list(ds.meta.episodes["length"])[:in_info] == [FRAMES] * in_info
            got = _episodes(ds)
            for e, entry in saved.items():
                assert entry["frames"] == FRAMES and len(got[e]) == FRAMES
                assert actions_digest(got[e]) == entry["sha"], f"episode {e} changed"
        kept = inspect_dataset(root).episodes
        assert kept == on_disk, (n, pause)
        reports.append((n, stage, native, len(saved), kept))
    ds = _load(root)
    assert inspect_dataset(root).consistent
    got = _episodes(ds)
    assert sorted(got) == list(range(ds.num_episodes)) and ds.num_episodes == kept + 2
    assert all(len(a) == FRAMES for a in got.values())
    np.testing.assert_array_equal(np.asarray(ds.hf_dataset["index"]), np.arange(ds.num_frames))
    for e, entry in _journal(journal).items():
        assert actions_digest(got[e]) == entry["sha"], f"episode {e} changed"
    digests = {actions_digest(a) for a in got.values()}
    assert len(digests) == len(got), "a resumed session replayed earlier episodes"
    stats = json.loads((root / "meta" / "stats.json").read_text())
    assert stats["index"]["count"] == [ds.num_frames]
    print("kills (session, stage, native, journaled, kept):", reports)


CAMERA = ["--robot.camera=front", "--robot.camera_width=32", "--robot.camera_height=24"]
VIDEO_KEY = "observation.images.front"


def test_a_camera_recording_killed_mid_episode_keeps_its_videos(recorder, tmp_path):
    """With a camera (32x24, video on), SIGKILL 3 frames into episode 2: episodes 0-1 load and
    their frames decode, one video file per episode; the resumed session clears the killed
    episode's staged frames and appends episode 2, whose frames decode too."""
    root, journal = tmp_path / "cam", tmp_path / "cam.jsonl"
    pause = {"frame": 2 * FRAMES + 3}
    status = recorder.session(
        _dexhand(root, 4) + CAMERA, tmp_path / "cam0.log", journal, pause, signal.SIGKILL
    )
    assert status == -signal.SIGKILL
    ds = _load(root)
    assert ds.num_episodes == 2 and len(list(root.glob("videos/*/*/*.mp4"))) == 2
    for i in (0, FRAMES - 1, FRAMES, 2 * FRAMES - 1):
        assert tuple(ds[i][VIDEO_KEY].shape) == (3, 24, 32)
    log = tmp_path / "cam1.log"
    assert recorder.session(_dexhand(root, 1) + CAMERA, log, journal, None, None) == 0
    assert "removed images/" in log.read_text()  # the killed episode's staged frames
    ds = _load(root)
    assert ds.num_episodes == 3 and inspect_dataset(root).consistent
    assert tuple(ds[3 * FRAMES - 1][VIDEO_KEY].shape) == (3, 24, 32)


def _interrupted(recorder, tmp_path: Path, name: str, sig: int, pause: dict, native=False):
    root = tmp_path / name
    argv = (_native if native else _dexhand)(root, 4)
    log = tmp_path / f"{name}.log"
    status = recorder.session(argv, log, tmp_path / f"{name}.jsonl", pause, sig, native=native)
    return status, root, log


def test_sigterm_and_sighup_end_dexhand_record_exactly_like_ctrl_c(recorder, tmp_path):
    """Signal 3 frames into episode 2: exit 130, 'interrupted', episodes 0-1 finalised, the
    same bytes of data whichever of SIGINT, SIGTERM or SIGHUP ended it."""
    pause = {"frame": 2 * FRAMES + 3}
    results = {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        status, root, log = _interrupted(recorder, tmp_path, sig.name, sig, pause)
        assert status == EXIT_ON_CTRL_C, log.read_text()[-3000:]
        assert log.read_text().splitlines()[-1] == "interrupted"
        assert inspect_dataset(root).consistent
        ds = _load(root)
        assert list(ds.meta.episodes["length"]) == [FRAMES, FRAMES]
        results[sig] = _episodes(ds)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        for e in (0, 1):
            np.testing.assert_array_equal(results[sig][e], results[signal.SIGINT][e])


def test_a_stop_signal_during_a_save_lets_the_episode_finish_saving(recorder, tmp_path):
    """SIGTERM while episode 1's data file is written: the save completes, then the session
    ends as on Ctrl-C with episodes 0 and 1, and nothing is left to repair."""
    pause = {"stage": "data", "save": 2}
    status, root, log = _interrupted(recorder, tmp_path, "term_in_save", signal.SIGTERM, pause)
    assert status == EXIT_ON_CTRL_C, log.read_text()[-3000:]
    assert inspect_dataset(root).consistent
    assert list(_load(root).meta.episodes["length"]) == [FRAMES, FRAMES]
    assert "finishing the episode being saved first" in log.read_text()


def test_sigterm_ends_native_lerobot_record_like_ctrl_c(recorder, tmp_path):
    """Native lerobot-record (patched through plugin discovery): SIGTERM, like SIGINT, ends in
    an escaped KeyboardInterrupt after lerobot finalised the dataset (episode 0 kept)."""
    pause = {"frame": FRAMES + 3}
    for sig in (signal.SIGINT, signal.SIGTERM):
        status, root, log = _interrupted(recorder, tmp_path, f"n{sig.name}", sig, pause, True)
        assert status == DIED_OF_SIGINT, log.read_text()[-3000:]
        assert "KeyboardInterrupt" in log.read_text()
        assert list(_load(root).meta.episodes["length"]) == [FRAMES]
