"""Every use of lerobot's private API, and every patch of a lerobot script, in one place.

Reason for the length: this is the one module that knows lerobot's internals (the bus
helpers, the durable-recording, teleop-recording and interrupt patches, each with a table of
why), so that an upgrade of lerobot is read and checked here and nowhere else.

All of it is tied to the pinned lerobot version (``LEROBOT_VERSION``, see ``constraints.txt``);
``tests/test_lerobot_compat.py`` checks that each private name still exists there, so an
upgrade fails
in one test that names what moved instead of deep inside a recording.
"""

from __future__ import annotations

import functools
import importlib
import importlib.metadata
import inspect
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

LEROBOT_VERSION = "0.6.1"

# MotorsBus template methods that dexhand.robots.bus.lerobot_hooks overrides, with why (the checked
# bus verifies every reply and maps SDK failures onto the project's errors at these points).
BUS_OVERRIDES: dict[str, str] = {
    "_connect": "open the port, set the baud rate and check the servos with our own errors",
    "_assert_motors_exist": "name a missing or wrong-model servo by joint",
    "_read": "a single register read through the checked transaction",
    "_write": "a single register write through the checked transaction",
    "_sync_read": "a sync read whose replies are each checked (id, length, checksum)",
    "_sync_write": "a sync write that drains stray bytes first",
}

# MotorsBus private helpers that the project calls, with why.
BUS_HELPERS: dict[str, str] = {
    "_encode_sign": "goal ticks -> the servo's sign-magnitude encoding, as lerobot does",
    "_decode_sign": "raw register bytes -> signed ticks, as lerobot does",
    "_id_to_name": "servo ID -> motor name from the bus's own table",
    "_setup_sync_reader": "the SDK's sync-read packet for (ids, address, length)",
}


def installed_lerobot_version() -> str:
    return importlib.metadata.version("lerobot")


def encode_sign(bus: Any, register: str, ticks: dict[int, int]) -> dict[int, int]:
    return bus._encode_sign(register, dict(ticks))


def decode_sign(bus: Any, register: str, raw: dict[int, int]) -> dict[int, int]:
    return bus._decode_sign(register, raw)


def id_to_name(bus: Any, motor_id: int) -> str:
    return bus._id_to_name(motor_id)


def setup_sync_reader(bus: Any, motor_ids: list[int], addr: int, length: int) -> None:
    bus._setup_sync_reader(motor_ids, addr, length)


@contextmanager
def wrapped_robot_factory(script: ModuleType, wrap: Callable[[Any], Any]) -> Iterator[None]:
    """Inside, the robot a lerobot script module builds passes through ``wrap`` first.

    Why: lerobot-replay/-record offer no hook to observe the robot they drive; the replay
    report needs every action sent and every observation read. The factory is wrapped once for
    good and ``wrap`` joins its list for the block: restoring the factory on the way out would
    also undo the patches installed on top of it meanwhile (the plugin's, at lerobot's first
    import of it).
    """
    make = script.make_robot_from_config
    if not hasattr(make, "robot_wraps"):
        original = make

        def make_robot_from_config(cfg: Any) -> Any:
            robot = original(cfg)
            for each in make_robot_from_config.robot_wraps:
                robot = each(robot)
            return robot

        make_robot_from_config.robot_wraps = []
        script.make_robot_from_config = make = make_robot_from_config
    make.robot_wraps.append(wrap)
    try:
        yield
    finally:
        make.robot_wraps.remove(wrap)


@contextmanager
def rendered_episodes(n: int) -> Iterator[None]:
    """Inside, lerobot-eval renders at most ``n`` episodes per task instead of 10.

    Why: lerobot-eval has no option for it, and each rendered episode costs CPU time.
    """
    import lerobot.scripts.lerobot_eval as script

    original = script.eval_policy_all
    n = max(0, int(n))

    def eval_policy_all(*args: Any, **kwargs: Any) -> Any:
        if kwargs.get("max_episodes_rendered"):
            kwargs["max_episodes_rendered"] = n
        return original(*args, **kwargs)

    script.eval_policy_all = eval_policy_all
    try:
        yield
    finally:
        script.eval_policy_all = original


# SVT-AV1, lerobot's default video encoder, raises the thread that opens it to SCHED_FIFO 99
# where it may (as root): the recording (or test) process then runs real-time, can starve the
# machine and, measured here, ran the test suite at a third of its speed. The policy it had is
# put back after each encode.
_SCHEDULING_WHY = "the thread's scheduling policy put back after encoding (SVT-AV1 sets FIFO 99)"

# lerobot internals the durable-recording patches replace or wrap (install_durable_recording),
# each with why. lerobot 0.6.1 keeps the episode parquet and meta/episodes open until the session
# finalises, so a killed session lost all its episodes (SPEC.md section 5).
DURABLE_PATCHES: dict[str, str] = {
    "lerobot.datasets.dataset_writer:pq": "data files written as *.partial, renamed when whole",
    "lerobot.datasets.dataset_metadata:pq": "meta/episodes: the same, no footerless file",
    "lerobot.datasets.io_utils:write_json": "info.json and stats.json replaced atomically",
    "lerobot.datasets.dataset_metadata:write_tasks": "tasks.parquet replaced atomically",
    "lerobot.datasets.dataset_writer:DatasetWriter.save_episode": "stop signals wait for the save",
    "lerobot.datasets.dataset_writer:DatasetWriter._save_episode_data": (
        "close each episode's data file as it is saved; a new file per episode"
    ),
    "lerobot.datasets.dataset_writer:DatasetWriter._save_episode_video": (
        "a new video file per episode: appending re-copies the file of the saved ones"
    ),
    "lerobot.datasets.dataset_writer:DatasetWriter.close_writer": "called after each episode",
    "lerobot.datasets.dataset_metadata:LeRobotDatasetMetadata._save_episode_metadata": (
        "write and close each episode's meta/episodes row as it is saved (lerobot buffers 10)"
    ),
    "lerobot.datasets.dataset_metadata:LeRobotDatasetMetadata._close_writer": "flush + close",
    "lerobot.datasets.dataset_writer:encode_video_frames": _SCHEDULING_WHY,
    "lerobot.datasets.dataset_tools:encode_video_frames": _SCHEDULING_WHY,
    "lerobot.datasets.video_utils:_CameraEncoderThread.run": _SCHEDULING_WHY,
    "lerobot.datasets.lerobot_dataset:LeRobotDataset.resume": (
        "repair a dataset a killed session left inconsistent before appending to it"
    ),
    "lerobot.scripts.lerobot_record:record": "SIGTERM and SIGHUP end a recording like Ctrl-C",
    "lerobot.scripts.lerobot_record:make_teleoperator_from_config": (
        "a resumed synthetic session continues the stream instead of replaying it"
    ),
}
_DURABLE = "__dexhand_durable__"  # marks a patched function, so installing twice is a no-op


def _lookup(target: str) -> tuple[Any, str, Any]:
    """``"pkg.mod:Cls.attr"`` -> (owner object, attribute name, current value)."""
    module_name, _, path = target.partition(":")
    owner: Any = importlib.import_module(module_name)
    *parents, name = path.split(".")
    for parent in parents:
        owner = getattr(owner, parent)
    return owner, name, inspect.getattr_static(owner, name, None)


@contextmanager
def _one_file_per_episode(info: Any, *fields: str) -> Iterator[None]:
    """Inside, lerobot's size limit of the given files is 0 MB: the next episode opens a new file.

    Why: a writer closed after each episode must never reopen (and truncate) a file that holds
    saved episodes; lerobot's own rollover picks the next file when the limit is reached.
    info.json keeps its value: the limit is 0 only while lerobot chooses the file.
    """
    saved = {f: getattr(info, f) for f in fields}
    for f in fields:
        setattr(info, f, 0)
    try:
        yield
    finally:
        for f, value in saved.items():
            setattr(info, f, value)


def _patch(target: str, make: Callable[[Any], Any], marker: str = _DURABLE) -> None:
    owner, name, current = _lookup(target)
    if getattr(getattr(current, "__func__", current), marker, False):
        return
    new = make(current)
    setattr(new.__func__ if isinstance(new, classmethod) else new, marker, True)
    setattr(owner, name, new)


def _durable_writer_methods() -> None:
    from dexhand.dataset import durable

    def save_episode(original: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(self: Any, *args: Any, **kwargs: Any) -> Any:
            with durable.saving():
                return original(self, *args, **kwargs)

        return functools.wraps(original)(wrapper)

    def save_data(original: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(self: Any, episode_buffer: dict) -> dict:
            try:
                with _one_file_per_episode(self._meta.info, "data_files_size_in_mb"):
                    metadata = original(self, episode_buffer)
            except BaseException:
                if hasattr(self._pq_writer, "discard"):  # a half-written file is never published
                    self._pq_writer.discard()
                    self._pq_writer = None
                raise
            self.close_writer()  # footer written, renamed into place: the episode's data is whole
            return metadata

        return functools.wraps(original)(wrapper)

    def save_video(original: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(self: Any, *args: Any, **kwargs: Any) -> dict:
            with _one_file_per_episode(self._meta.info, "video_files_size_in_mb"):
                return original(self, *args, **kwargs)

        return functools.wraps(original)(wrapper)

    def save_metadata(original: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(self: Any, episode_dict: dict) -> None:
            with _one_file_per_episode(self.info, "data_files_size_in_mb"):
                original(self, episode_dict)
            self._close_writer()  # the row is on disk in its own, complete file

        return functools.wraps(original)(wrapper)

    prefix = "lerobot.datasets.dataset_"
    _patch(f"{prefix}writer:DatasetWriter.save_episode", save_episode)
    _patch(f"{prefix}writer:DatasetWriter._save_episode_data", save_data)
    _patch(f"{prefix}writer:DatasetWriter._save_episode_video", save_video)
    _patch(f"{prefix}metadata:LeRobotDatasetMetadata._save_episode_metadata", save_metadata)


def _durable_sessions() -> None:
    from dexhand.dataset import durable, repair

    resumed: dict[str, int] = {}  # episodes in the dataset the current session resumed

    def resume(original: classmethod) -> classmethod:
        func = original.__func__

        def wrapper(cls: Any, repo_id: str, root: Any = None, *args: Any, **kwargs: Any) -> Any:
            if root and (Path(root) / "meta" / "info.json").is_file():
                repair.repair_dataset(root)
            dataset = func(cls, repo_id, root, *args, **kwargs)
            resumed["episodes"] = dataset.meta.total_episodes
            return dataset

        return classmethod(functools.wraps(func)(wrapper))

    def record(original: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            resumed.clear()
            with durable.stop_on_signals():
                return original(*args, **kwargs)

        return functools.wraps(original)(wrapper)

    def make_teleop(original: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(config: Any) -> Any:
            teleop = original(config)
            connect = teleop.connect

            def connect_continued(*args: Any, **kwargs: Any) -> Any:
                durable.continue_synthetic_stream(teleop.config, resumed.get("episodes", 0))
                return connect(*args, **kwargs)

            teleop.connect = connect_continued  # the dataset is resumed between make and connect
            return teleop

        return functools.wraps(original)(wrapper)

    _patch("lerobot.datasets.lerobot_dataset:LeRobotDataset.resume", resume)
    _patch("lerobot.scripts.lerobot_record:record", record)
    _patch("lerobot.scripts.lerobot_record:make_teleoperator_from_config", make_teleop)


def _keep_scheduling(original: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if not hasattr(os, "sched_getscheduler"):  # not Linux
            return original(*args, **kwargs)
        before = (os.sched_getscheduler(0), os.sched_getparam(0))
        try:
            return original(*args, **kwargs)
        finally:
            if (os.sched_getscheduler(0), os.sched_getparam(0)) != before:
                os.sched_setscheduler(0, *before)

    return functools.wraps(original)(wrapper)


def install_durable_recording() -> None:
    """Every saved episode stays loadable whatever happens to the process afterwards.

    Idempotent; run by the registrations, so native ``lerobot-record`` gets it through plugin
    discovery and ``dexhand record`` through :func:`register_all`. See ``DURABLE_PATCHES``.
    """
    from lerobot.datasets import dataset_metadata, dataset_writer, io_utils

    from dexhand.dataset import durable

    dataset_writer.pq = durable.DurableParquet()
    dataset_metadata.pq = durable.DurableParquet()
    io_utils.write_json = durable.atomic_write_json
    dataset_metadata.write_tasks = durable.atomic_write_tasks
    _durable_writer_methods()
    _durable_sessions()
    for target in ("dataset_writer:encode_video_frames", "dataset_tools:encode_video_frames",
                   "video_utils:_CameraEncoderThread.run"):  # fmt: skip
        _patch(f"lerobot.datasets.{target}", _keep_scheduling)


# lerobot-record internals wrapped so that a teleoperator or a robot can add per-frame dataset
# features (install_teleop_recording), each with why. lerobot-record builds the dataset's
# features from the robot's observation alone and folds scalar floats into observation.state
# (SPEC.md section 5); a device with ``recorded_features`` / ``recorded_frame()`` (the gesture
# teleoperator's human keypoints, dexhand_sim's episode outcome) gets its own features, and a
# teleoperator with ``bind_robot`` (a scripted expert) the robot it drives.
TELEOP_RECORDING_PATCHES: dict[str, str] = {
    "lerobot.scripts.lerobot_record:make_robot_from_config": (
        "remember the session's robot for its recorded_features"
    ),
    "lerobot.scripts.lerobot_record:make_teleoperator_from_config": (
        "remember the session's teleoperator for its recorded_features"
    ),
    "lerobot.scripts.lerobot_record:combine_feature_dicts": (
        "the one place record() composes the dataset's features: add the devices'"
    ),
    "lerobot.scripts.lerobot_record:record_loop": (
        "each frame gains the devices' recorded_frame(); a scripted teleoperator is bound"
    ),
    "lerobot.datasets.dataset_writer:compute_episode_stats": (
        "NaN rows (hand lost) left out of a recorded feature's stats: stats.json stays JSON"
    ),
    "lerobot.utils.keyboard_input:create_key_listener": (
        "the recording's keys also take OUTCOME_KEY: the operator marks the episode successful"
    ),
}
# The operator's key for "this episode succeeded" (the real hand has no success rule): from the
# press on, the episode's frames carry next.success (a robot's recorded_frame reads
# operator_marked_success()); every episode starts unmarked.
OUTCOME_KEY = "s"
_outcome = {"marked": False}


def operator_marked_success() -> bool:
    """Whether the operator pressed OUTCOME_KEY in the episode being recorded."""
    return _outcome["marked"]


def _outcome_key(original: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(dispatch: Callable[[str], None], *args: Any, **kwargs: Any) -> Any:
        def on_key(name: str) -> None:
            if name.lower() != OUTCOME_KEY:
                return dispatch(name)
            if not _outcome["marked"]:
                print(f"episode marked successful ({OUTCOME_KEY!r}): next.success is set from here")
            _outcome["marked"] = True

        help_text = kwargs.get("controls_help", "")
        kwargs["controls_help"] = f"{help_text}, {OUTCOME_KEY}=success" if help_text else help_text
        return original(on_key, *args, **kwargs)

    return functools.wraps(original)(wrapper)


_TELEOP = "__dexhand_teleop_recording__"
_session: dict[str, Any] = {}  # the robot and teleoperator of the lerobot-record session


def _nan_free_stats(original: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(episode_data: dict, features: dict, *args: Any, **kwargs: Any) -> dict:
        import numpy as np

        data = dict(episode_data)
        for key, value in episode_data.items():
            ft = features.get(key, {})
            if ft.get("dtype") == "float32" and isinstance(value, np.ndarray) and value.ndim > 2:
                rows = np.isfinite(value.reshape(len(value), -1)).all(axis=1)
                if not rows.all():  # keep what was measured; all lost: zeros, not NaN
                    data[key] = value[rows] if rows.sum() >= 2 else np.zeros_like(value[:2])
        return original(data, features, *args, **kwargs)

    return functools.wraps(original)(wrapper)


def _teleop_record_loop(original: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        teleop, dataset = kwargs.get("teleop"), kwargs.get("dataset")
        robot = kwargs.get("robot", args[0] if args else None)
        if callable(getattr(teleop, "bind_robot", None)):
            teleop.bind_robot(robot)
        if dataset is not None:  # an episode starts (a reset phase records nothing)
            _outcome["marked"] = False
        extras = [f for d in (robot, teleop) if callable(f := getattr(d, "recorded_frame", None))]
        if dataset is None or not extras:
            return original(*args, **kwargs)
        add_frame = dataset.add_frame

        def add_with_teleop(frame: dict) -> None:
            add_frame({**frame, **{k: v for extra in extras for k, v in extra().items()}})

        dataset.add_frame = add_with_teleop  # this episode's frames only
        try:
            return original(*args, **kwargs)
        finally:
            del dataset.add_frame

    return functools.wraps(original)(wrapper)


def install_teleop_recording() -> None:
    """lerobot-record keeps what a teleoperator adds to each frame; see TELEOP_RECORDING_PATCHES.

    Idempotent; run by the registrations after :func:`install_durable_recording`.
    """

    def remember(role: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
        def make(original: Callable[..., Any]) -> Callable[..., Any]:
            def wrapper(config: Any) -> Any:
                _session[role] = device = original(config)
                return device

            return functools.wraps(original)(wrapper)

        return make

    def combine(original: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*dicts: dict) -> dict:
            features = original(*dicts)
            for role in ("robot", "teleop"):
                extra = getattr(_session.pop(role, None), "recorded_features", None) or {}
                clash = sorted(set(extra) & set(features))
                if clash:
                    raise ValueError(f"{role} features {clash} clash with the dataset's")
                features = {**features, **extra}
            return features

        return functools.wraps(original)(wrapper)

    script = "lerobot.scripts.lerobot_record"
    _patch(f"{script}:make_robot_from_config", remember("robot"), _TELEOP)
    _patch(f"{script}:make_teleoperator_from_config", remember("teleop"), _TELEOP)
    _patch(f"{script}:combine_feature_dicts", combine, _TELEOP)
    _patch(f"{script}:record_loop", _teleop_record_loop, _TELEOP)
    _patch("lerobot.datasets.dataset_writer:compute_episode_stats", _nan_free_stats, _TELEOP)
    _patch("lerobot.utils.keyboard_input:create_key_listener", _outcome_key, _TELEOP)


# lerobot-train internals wrapped so that Ctrl-C keeps the training done so far
# (checkpoint_on_interrupt), each with why. lerobot-train saves only every save_freq steps and
# dies on KeyboardInterrupt wherever it is, so an interrupted run kept nothing since its last
# save (nothing at all in a run shorter than save_freq).
INTERRUPT_PATCHES: dict[str, str] = {
    "lerobot.scripts.lerobot_train:should_save_checkpoint": (
        "after a Ctrl-C the step in progress ends with lerobot's own checkpoint"
    ),
    "lerobot.scripts.lerobot_train:update_last_checkpoint": (
        "once that checkpoint is the last one, the run stops (KeyboardInterrupt)"
    ),
}


@contextmanager
def checkpoint_on_interrupt() -> Iterator[dict[str, bool]]:
    """Inside, the first Ctrl-C lets lerobot-train finish its step, save a checkpoint (``last``
    points to it, so ``--resume`` continues from there) and stop with KeyboardInterrupt; a
    second Ctrl-C stops at once. Yields the state (``interrupted``)."""
    import signal

    import lerobot.scripts.lerobot_train as script

    state = {"interrupted": False}
    should_save, update_last = script.should_save_checkpoint, script.update_last_checkpoint

    def on_sigint(signum: int, frame: Any) -> None:
        state["interrupted"] = True
        signal.signal(signal.SIGINT, signal.default_int_handler)  # a second Ctrl-C: at once

    def should_save_checkpoint(*args: Any, **kwargs: Any) -> bool:
        return state["interrupted"] or should_save(*args, **kwargs)

    def update_last_checkpoint(*args: Any, **kwargs: Any) -> Any:
        out = update_last(*args, **kwargs)
        if state["interrupted"]:
            raise KeyboardInterrupt
        return out

    import threading

    if threading.current_thread() is not threading.main_thread():  # signals reach main only
        yield state
        return
    previous = signal.signal(signal.SIGINT, on_sigint)
    script.should_save_checkpoint = should_save_checkpoint
    script.update_last_checkpoint = update_last_checkpoint
    try:
        yield state
    finally:
        script.should_save_checkpoint, script.update_last_checkpoint = should_save, update_last
        signal.signal(signal.SIGINT, previous)


def missing_private_names() -> list[str]:
    """Private lerobot names used above that the installed lerobot no longer has."""
    from lerobot.motors.motors_bus import MotorsBus
    from lerobot.scripts import lerobot_eval, lerobot_replay

    missing = [
        f"MotorsBus.{name}"
        for name in (*BUS_OVERRIDES, *BUS_HELPERS)
        if not inspect.isfunction(getattr(MotorsBus, name, None))
    ]
    for module, name in (
        (lerobot_replay, "make_robot_from_config"),
        (lerobot_eval, "eval_policy_all"),
    ):
        if not callable(getattr(module, name, None)):
            missing.append(f"{module.__name__}.{name}")
    for target in (*DURABLE_PATCHES, *TELEOP_RECORDING_PATCHES, *INTERRUPT_PATCHES):
        try:
            found = _lookup(target)[2]
        except (ImportError, AttributeError):
            found = None
        if found is None:
            missing.append(target)
    from lerobot.datasets.utils import DatasetInfo

    for name in ("data_files_size_in_mb", "video_files_size_in_mb"):  # _one_file_per_episode
        if name not in DatasetInfo.__dataclass_fields__:
            missing.append(f"DatasetInfo.{name}")
    return missing
