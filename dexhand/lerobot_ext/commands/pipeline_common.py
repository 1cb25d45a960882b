"""Shared plumbing of ``dexhand record|replay|train|eval|demo``: run lerobot's own scripts.

The project commands are thin: they turn a few project options into lerobot CLI arguments
(``--dataset.root=datasets/<name>``, ``--dataset.push_to_hub=false``, ...) and call lerobot's
script function in-process, exactly as ``lerobot-record`` & co. would. Anything after the
project options is passed through unchanged, so every lerobot option stays reachable.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import inspect
import json
import logging
import os
import sys
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

DATASETS_ROOT = Path("datasets")
OUTPUTS_ROOT = Path("outputs")
LOCAL_NAMESPACE = "local"

# lerobot script module -> the @parser.wrap() function its ``main()`` calls.
_SCRIPTS = {
    "record": ("lerobot.scripts.lerobot_record", "record"),
    "replay": ("lerobot.scripts.lerobot_replay", "replay"),
    "train": ("lerobot.scripts.lerobot_train", "train"),
    "eval": ("lerobot.scripts.lerobot_eval", "eval_main"),
    "teleoperate": ("lerobot.scripts.lerobot_teleoperate", "teleoperate"),
    "rollout": ("lerobot.scripts.lerobot_rollout", "rollout"),
    "edit-dataset": ("lerobot.scripts.lerobot_edit_dataset", "edit_dataset"),
}


def offline_defaults() -> None:
    """No hub traffic and headless MuJoCo unless the user chose otherwise."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("MUJOCO_GL", "egl")


def resolve_dataset(name_or_path: str | Path, root: Path | None = None) -> tuple[str, Path]:
    """``(repo_id, root)`` of a dataset given by name (``demo`` -> ``datasets/demo``) or path.

    A bare name lives under ``datasets/``; anything with a path separator is used as given.
    The repo_id is ``local/<folder name>``: a label only, nothing is pushed unless asked.
    """
    text = str(name_or_path).strip()
    if not text:
        raise ValueError("a dataset name or path is required (e.g. --dataset demo)")
    path = Path(text)
    if len(path.parts) == 1 and not path.is_absolute():
        path = (root if root is not None else DATASETS_ROOT) / path
    return f"{LOCAL_NAMESPACE}/{path.name}", path


def dataset_exists(root: Path) -> bool:
    """True when ``root`` holds a finalised LeRobotDataset (its ``meta/info.json``)."""
    return (Path(root) / "meta" / "info.json").is_file()


def episode_count(root: Path) -> int:
    """Episodes a (finalised) dataset holds; 0 when there is none."""
    info = Path(root) / "meta" / "info.json"
    return int(json.loads(info.read_text())["total_episodes"]) if info.is_file() else 0


def cli_value(value: Any) -> str:
    """A Python value as draccus parses it on the command line."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(cli_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ",".join(f"{k}: {cli_value(v)}" for k, v in value.items()) + "}"
    return str(value)


def lerobot_args(options: Mapping[str, Any], extra: list[str] | None = None) -> list[str]:
    """``{"dataset.root": p}`` -> ``["--dataset.root=p"]``; ``extra`` (user's) goes last.

    A key the user also passes in ``extra`` is dropped from the defaults, so the user's value
    wins without draccus seeing the option twice.
    """
    extra = list(extra or [])
    given = {a.split("=", 1)[0].lstrip("-") for a in extra if a.startswith("--")}
    args = [f"--{k}={cli_value(v)}" for k, v in options.items() if k not in given]
    return args + extra


@contextmanager
def _argv(argv: list[str]) -> Iterator[None]:
    saved = sys.argv
    sys.argv = argv
    try:
        yield
    finally:
        sys.argv = saved


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch threads (unchanged when ``n`` is falsy), then restore."""
    import torch

    saved = torch.get_num_threads()
    if n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(saved)


def run_lerobot(script: str, args: list[str], **kwargs: Any) -> Any:
    """Run lerobot's ``script`` (record, replay, train, eval, ...) in this process.

    Plugins are registered as ``lerobot-<script>`` does; ``kwargs`` go to the script function
    (``record`` takes processor pipelines). Returns what the function returns.
    """
    if script not in _SCRIPTS:
        raise ValueError(f"unknown lerobot script {script!r}; known: {sorted(_SCRIPTS)}")
    offline_defaults()
    module_name, func_name = _SCRIPTS[script]
    module = importlib.import_module(module_name)
    from lerobot.utils.import_utils import register_third_party_plugins

    import dexhand.lerobot_ext.registrations

    dexhand.lerobot_ext.registrations.register_all()  # also works from a source checkout
    register_third_party_plugins()
    with _argv([f"lerobot-{script}", *args]), _short_usage(script), _no_config_dump():
        return getattr(module, func_name)(**kwargs)


def _is_config_dump(record: logging.LogRecord) -> bool:
    """lerobot's scripts log their whole config first, as a pretty-printed dict."""
    message = record.msg if isinstance(record.msg, str) else ""
    return record.levelno == logging.INFO and message.startswith("{") and "\n" in message


@contextmanager
def _no_config_dump() -> Iterator[None]:
    """Leave lerobot's config dump out of the output, unless ``--verbose`` (DEXHAND_VERBOSE).

    On the root logger, where lerobot's ``logging.info`` goes: its ``init_logging()`` replaces
    the handlers, not the logger's filters."""
    if os.environ.get("DEXHAND_VERBOSE", "") not in ("", "0"):
        yield
        return
    root = logging.getLogger()
    drop = logging.Filter()
    drop.filter = lambda record: not _is_config_dump(record)  # type: ignore[method-assign]
    root.addFilter(drop)
    try:
        yield
    finally:
        root.removeFilter(drop)


@contextmanager
def _short_usage(script: str) -> Iterator[None]:
    """A bad lerobot option prints one usage line instead of lerobot-<script>'s whole option
    list (810 lines for train): the error line after it names the option."""
    original = argparse.ArgumentParser.format_usage

    def format_usage(parser: argparse.ArgumentParser) -> str:
        if parser.prog == f"lerobot-{script}":
            return f"usage: lerobot-{script} [options] (all of them: lerobot-{script} --help)\n"
        return original(parser)

    argparse.ArgumentParser.format_usage = format_usage  # type: ignore[method-assign]
    try:
        yield
    finally:
        argparse.ArgumentParser.format_usage = original  # type: ignore[method-assign]


def add_passthrough(parser: argparse.ArgumentParser, script: str) -> None:
    """Options after ``--`` go to lerobot-<script> unchanged (and override our defaults)."""
    parser.add_argument(
        "lerobot_args",
        nargs=argparse.REMAINDER,
        metavar="-- LEROBOT_OPTIONS",
        help=f"options after -- are passed to lerobot-{script} (e.g. -- --policy.device=cpu)",
    )


def passthrough(args: argparse.Namespace) -> list[str]:
    """The ``--key=value`` options given after ``--``."""
    extra = [a for a in getattr(args, "lerobot_args", None) or [] if a != "--"]
    bad = [a for a in extra if not (a.startswith("--") and "=" in a)]
    if bad:
        raise SystemExit(
            f"unrecognised arguments {bad}: options passed on to lerobot must be written "
            "--key=value after -- (e.g. -- --policy.device=cpu)"
        )
    return extra


def options_from(
    args: argparse.Namespace, *funcs: Callable[..., Any], **given: Any
) -> dict[str, Any]:
    """The keyword arguments of ``funcs`` found in the parsed ``args``, for ``run(args)``.

    A command's options are named after its function's parameters (``--batch-size`` is
    ``batch_size``), so they pass through by name; ``extra`` is the lerobot passthrough, and
    ``given`` (options the command parses further) wins.
    """
    named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    names = {
        name
        for func in funcs
        for name, param in inspect.signature(func).parameters.items()
        if param.kind in named
    }
    options = {name: getattr(args, name) for name in names if hasattr(args, name)}
    if "extra" in names:
        options["extra"] = passthrough(args)
    return {**options, **given}


def load_preset(kind: str, name_or_path: str | Path) -> dict[str, Any]:
    """A preset of lerobot options: ``configs/<kind>/<name>.yaml`` or a YAML file path.

    Presets are flat mappings ``{"policy.type": "dexbc", "steps": 3000, ...}`` of lerobot CLI
    options (dotted keys, no leading ``--``), so they compose with command-line overrides.
    """
    import yaml

    import dexhand.configs

    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = Path(dexhand.configs.__file__).parent / kind / f"{name_or_path}.yaml"
    if not path.is_file():
        folder = Path(dexhand.configs.__file__).parent / kind
        known = sorted(p.stem for p in folder.glob("*.yaml"))
        raise SystemExit(f"no {kind} preset {str(name_or_path)!r}: known presets {known}")
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict) or not all(isinstance(k, str) for k in data):
        raise SystemExit(f"{path}: a preset must map lerobot option names to values")
    return data


@contextmanager
def logged(path: Path) -> Iterator[None]:
    """Send lerobot's console output (logs, progress bars) of one stage to ``path``, and what
    C libraries print on the process's stdout and stderr (libav's muxer notes per video)."""
    import logging

    path.parent.mkdir(parents=True, exist_ok=True)
    root_logger = logging.getLogger()
    handlers, level = list(root_logger.handlers), root_logger.level
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    saved = os.dup(1), os.dup(2)
    try:
        with open(path, "a") as log, contextlib.redirect_stdout(log):
            with contextlib.redirect_stderr(log):
                os.dup2(log.fileno(), 1)
                os.dup2(log.fileno(), 2)
                yield
    finally:  # lerobot's init_logging() replaced the handlers with ones on the log file
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)
        root_logger.handlers[:] = handlers
        root_logger.setLevel(level)
