"""``dexhand record``: lerobot-record of teleoperated episodes into ``datasets/<name>``.

Defaults (``configs/record/sim.yaml`` or ``real.yaml``): the gesture teleoperator
(``dexhand_gesture``) drives ``dexhand_sim`` or the real ``dexhand``; nothing is pushed to a hub;
a dataset that already exists is resumed (new episodes are appended), so a recording session
can be split over several runs. Ctrl-C stops the recording: lerobot finalises the dataset with
every episode saved so far (the episode in progress is dropped); SIGTERM and SIGHUP do the same.

Durable (:mod:`dexhand.dataset.durable`, installed by the registrations, so native
``lerobot-record`` too): each episode's files are complete on disk when it is saved, so even
SIGKILL or a power loss keeps every saved episode. Resuming first checks the files against the
metadata and repairs a dataset a killed session left inconsistent to its last consistent episode,
saying what it dropped (:mod:`dexhand.dataset.repair`); a resumed synthetic source gets a new
seed, so the new episodes are not a replay of the first session's.
"""

from __future__ import annotations

import argparse
import difflib
import shutil
import sys
from pathlib import Path
from typing import Any

from dexhand.errors import OptionError, require_at_least, require_positive
from dexhand.lerobot_ext.cli import add_command
from dexhand.lerobot_ext.commands import pipeline_common as common
from dexhand.tasks import TASK_DESCRIPTIONS, TASKS
from dexhand.teleop.tracking import check_video_source

# Hand-pose sources no person drives: a recording from them may run in shards.
UNATTENDED_SOURCES = ("synthetic", "operator")


def register(sub: argparse._SubParsersAction) -> None:
    parser = add_command(sub, "record", __doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="dataset name under datasets/ or a path")
    parser.add_argument(
        "--task",
        required=True,
        help=f"task name ({', '.join(TASKS)}) or free text",
    )
    parser.add_argument("--preset", default="sim", help="configs/record/<preset>.yaml: sim, real")
    parser.add_argument("--episodes", type=int, default=None, help="episodes to record now")
    parser.add_argument("--episode-s", type=float, default=None, help="seconds per episode")
    parser.add_argument("--reset-s", type=float, default=None, help="seconds between episodes")
    parser.add_argument("--fps", type=int, default=None)
    parser.add_argument("--source", default=None, help="teleop.source, e.g. webcam:0, synthetic:3")
    parser.add_argument("--port", default=None, help="serial port of the real hand")
    parser.add_argument("--display", action="store_true",
                        help="the operator's view in rerun (dexhand_gesture)")  # fmt: skip
    parser.add_argument("--display-save", default=None, metavar="FILE.rrd",
                        help="write the operator's view to a rerun file")  # fmt: skip
    parser.add_argument(
        "--no-resume", action="store_true", help="fail instead of appending to an existing dataset"
    )
    parser.add_argument(
        "--workers", type=int, default=1, help="processes sharing a simulated recording (merged)"
    )
    parser.add_argument(
        "--first-episode", type=int, default=None, help="dexhand_sim: index of the first episode"
    )
    common.add_passthrough(parser, "record")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    options = common.options_from(args, record_args, resume=None if not args.no_resume else False)
    require_at_least("--workers", args.workers, 1)
    if args.workers > 1:
        root = record_in_shards(args.workers, **options)
    else:
        root = record(**options)
    print(f"dataset: {root}")
    return 0


def record_in_shards(workers: int, dataset: str | Path, task: str, **options: Any) -> Path:
    """``--workers N``: the episodes shared by N processes on simulated time, then merged
    (:mod:`dexhand.lerobot_ext.sharded_record`)."""
    from dexhand.lerobot_ext.sharded_record import record_sharded

    if options.pop("first_episode", None) is not None:
        raise OptionError("--first-episode and --workers: the shards choose their own ranges")
    if options.pop("resume", None) is False and common.dataset_exists(
        common.resolve_dataset(dataset)[1]
    ):
        raise OptionError(f"the dataset {dataset} exists and --no-resume was given")
    kind = str(options.get("source") or "synthetic").split(":")[0]
    if kind not in UNATTENDED_SOURCES:
        raise OptionError(
            f"--workers shards a recording nobody attends: --source {options['source']} is a "
            f"person's camera or video (use one of {', '.join(UNATTENDED_SOURCES)})"
        )
    episodes = options.pop("episodes", None)
    if episodes is None:
        episodes = int(common.load_preset("record", options.get("preset", "sim"))[
            "dataset.num_episodes"])  # fmt: skip
    record_args(dataset, task, episodes=episodes, **options)  # bad input fails here, not in a shard
    return record_sharded(record, dataset, task, episodes, workers, **options)


def task_text(task: str) -> str:
    """The env's description of a known task name (so eval and data agree); else ``task``,
    free text, which must read as a sentence: a single word that is no task name is a typo."""
    if task in TASK_DESCRIPTIONS:
        return TASK_DESCRIPTIONS[task]
    if len(task.split()) == 1:
        close = difflib.get_close_matches(task, TASKS, n=1)
        hint = f"did you mean {close[0]}? " if close else ""
        raise OptionError(
            f"--task {task!r} is no task name ({', '.join(TASKS)}); {hint}free text for a task "
            "of your own is recorded as given, but must be more than one word"
        )
    return task


def announce(root: Path, resume: bool, task: str) -> None:
    """Say before recording whether the session appends and what task text it records."""
    if resume:
        episodes = saved_episodes(root)
        print(f"appending to {root} ({episodes} episodes saved so far)")
    text = TASK_DESCRIPTIONS.get(task)
    print(f"task: {task} ({text!r})" if text else f"task (free text): {task!r}")


def saved_episodes(root: Path) -> int:
    """:func:`episode_count`, 0 where info.json cannot be read (the repair reports that)."""
    try:
        return common.episode_count(root)
    except (OSError, ValueError, KeyError, TypeError):
        return 0


def refuse_empty_recording(episodes: int | None) -> None:
    """A session must record at least one episode: ``--episodes 0`` used to leave an empty stub
    dataset (an ``info.json`` and nothing to load) that the next run then resumed."""
    if episodes is not None and episodes < 1:
        raise SystemExit(
            f"--episodes must be at least 1 (got {episodes}): a recording of no episodes "
            "would leave an empty dataset"
        )


def record_args(
    dataset: str | Path,
    task: str,
    preset: str | Path = "sim",
    episodes: int | None = None,
    episode_s: float | None = None,
    reset_s: float | None = None,
    fps: int | None = None,
    source: str | None = None,
    port: str | None = None,
    resume: bool | None = None,
    display: bool = False,
    display_save: str | None = None,
    first_episode: int | None = None,
    extra: list[str] | None = None,
) -> tuple[list[str], Path]:
    """The lerobot-record arguments and the dataset root (``resume=None``: if it exists)."""
    repo_id, root = common.resolve_dataset(dataset)
    if not str(task).strip():
        raise SystemExit("--task must not be empty")
    refuse_empty_recording(episodes)
    require_positive("--episode-s", episode_s, ": an episode needs at least one frame")
    require_at_least("--reset-s", reset_s, 0)
    require_at_least("--fps", fps, 1)
    options: dict[str, Any] = dict(common.load_preset("record", preset))
    options.update(
        {
            "dataset.repo_id": repo_id,
            "dataset.root": root,
            "dataset.single_task": task_text(task),
            "resume": common.dataset_exists(root) if resume is None else resume,
        }
    )
    optional = {
        "dataset.num_episodes": episodes,
        "dataset.episode_time_s": episode_s,
        "dataset.reset_time_s": reset_s,
        "dataset.fps": fps,
        "teleop.source": source,
        "robot.port": port,
        "teleop.display": True if display else None,
        "teleop.display_save": display_save,
        "robot.first_episode": first_episode,
    }
    options.update({k: v for k, v in optional.items() if v is not None})
    if str(options.get("robot.type")) == "dexhand_sim" and "dataset.fps" in options:
        options.setdefault("robot.control_hz", options["dataset.fps"])  # one tick per frame
    if options["resume"] is False and common.dataset_exists(root):
        raise OptionError(
            f"the dataset {root} exists and --no-resume was given: leave out --no-resume to "
            "add episodes to it, or give a new --dataset"
        )
    args = common.lerobot_args(options, extra)
    given = dict(a[2:].split("=", 1) for a in args if a.startswith("--") and "=" in a)
    refuse_empty_passthrough(given)
    require_port(given, preset)
    check_video_source(given.get("teleop.source"))
    return args, root


def refuse_empty_passthrough(given: dict[str, str]) -> None:
    """The same checks on the counts passed through to lerobot after ``--`` (or set by a
    preset); a value that does not parse is left to draccus, which names it."""
    episodes, seconds = given.get("dataset.num_episodes"), given.get("dataset.episode_time_s")
    if episodes is not None and episodes.lstrip("-").isdigit():
        refuse_empty_recording(int(episodes))
    try:
        episode_s = float(seconds) if seconds is not None else None
    except ValueError:
        return
    require_positive("--dataset.episode_time_s", episode_s, ": an episode needs a frame")


def require_port(given: dict[str, str], preset: str | Path) -> None:
    """The real hand needs its serial port: say which option gives it (lerobot's draccus
    reports "`robot`: Missing required field(s) `port`" and exits 1 without the command)."""
    if given.get("robot.type") == "dexhand" and given.get("robot.port", "null") == "null":
        raise OptionError(
            f"--preset {preset} records on the real hand: give its serial port with --port "
            "(e.g. /dev/ttyUSB0, or the pty `dexhand emulate` prints)"
        )


def record(dataset: str | Path, task: str, **kwargs: Any) -> Path:
    """Run lerobot-record (see :func:`record_args`); returns the dataset root."""
    args, root = record_args(dataset, task, **kwargs)
    announce(root, "--resume=true" in args, str(task))
    root.parent.mkdir(parents=True, exist_ok=True)
    existed = root.exists()
    try:
        common.run_lerobot("record", args)
    finally:
        drop_empty_stub(root, existed)
    return root


def drop_empty_stub(root: Path, existed: bool) -> None:
    """A session that created ``root`` and saved no episode (its camera failed, a stop before
    the first save) leaves only lerobot's metadata stub: removed, so that the next run starts
    afresh instead of resuming a dataset nothing can load."""
    if existed or not root.is_dir() or common.episode_count(root) > 0:
        return
    if any(p.suffix in (".parquet", ".mp4") for p in root.rglob("*")):
        return  # episode files without metadata: for the repair on resume, not for deletion
    shutil.rmtree(root)
    print(f"no episode was saved: removed the empty dataset stub {root}", file=sys.stderr)
