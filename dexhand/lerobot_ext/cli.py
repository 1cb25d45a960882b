"""The ``dexhand`` command: thin subcommands with the project's defaults.

Each subcommand lives in its own module under ``dexhand.lerobot_ext.commands`` exposing
``register(subparsers)``, which adds an argparse parser whose ``func`` runs it. Only the
module of the command being run is imported, so ``dexhand --help`` stays fast.

Errors. A *user error* is printed as one line, ``dexhand <command>: error: <message>``, and
exits with code 2 (argparse's code for bad usage); ``--debug`` (anywhere on the command line,
or ``DEXHAND_DEBUG=1``) prints the traceback as well. The lerobot-backed commands leave out
the config dump each lerobot script logs first (25-150 lines); ``--verbose`` keeps it.
User errors are (:data:`USER_ERRORS`):

- :class:`dexhand.errors.DexHandUserError` and its subclasses (``HandConfigError``, ...);
- ``ValueError``: the project's convention for bad input is a ``ValueError`` whose message
  names the file, the field or the option (loaders, configs, the safety contract), and so is
  lerobot's (its config checks, "no data for episode ...");
- the ``OSError`` kinds a user causes and fixes: a file or folder missing, in the way or not
  permitted (``FileNotFoundError``, ``FileExistsError``, ``IsADirectoryError``,
  ``NotADirectoryError``, ``PermissionError``), and ``ConnectionError`` (a port, a servo or a
  camera that is not there: the bus errors and lerobot's device errors derive from it);
- ``SystemExit`` with a message (argparse-style checks in the commands), and draccus's
  ``ParsingError`` (a lerobot option that is missing or does not parse, e.g. ``robot.port``).

Anything else (``TypeError``, ``KeyError``, ``ZeroDivisionError``, ...) is a bug of the project
and keeps its traceback. Ctrl-C exits with 130.

Video backend. lerobot probes ``torchcodec`` whenever it makes a dataset config or opens a
dataset, and where torchcodec is installed but its FFmpeg libraries do not load it logs the
whole loader error (about 100 lines) every time before falling back to PyAV. The
lerobot-backed commands decide once, up front (:func:`choose_video_backend`).
"""

from __future__ import annotations

import argparse
import ctypes.util
import importlib
import importlib.util
import logging
import os
import sys
import traceback
from pathlib import Path

from dexhand.errors import DexHandUserError

# (subcommand, module under dexhand.lerobot_ext.commands, one-line help)
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("model", "model", "export the hand as URDF or MJCF"),
    ("analyze", "analyze", "the paper's kinematic analysis (workspace, SLI, continuity)"),
    ("emulate", "emulate", "serve an emulated 16-servo bus on a pseudo-terminal"),
    (
        "burn-in",
        "burn_in",
        "hours on the hand or its emulator, measured, before a recording day",
    ),
    ("track", "track", "MediaPipe hand keypoints from a video file"),
    ("retarget", "retarget", "retarget human keypoints to robot joint angles"),
    ("teleop", "teleop", "live gesture teleoperation of the sim or real hand"),
    ("record", "record", "record teleoperated episodes into a LeRobot dataset"),
    ("replay", "replay", "replay a recorded episode on the sim or real hand"),
    ("train", "train", "train a policy with lerobot-train and the project's presets"),
    ("eval", "evaluate", "evaluate a policy in the simulated task suite"),
    ("demo", "demo", "the embedded end-to-end demo"),
    ("design", "design", "optimise the hand design from human motion; compare designs"),
    ("retarget-dataset", "retarget_dataset", "re-target a dataset's keypoints to a hand config"),
    ("keep-successful", "keep_successful", "a copy of a dataset with its successful episodes"),
    ("benchmark", "benchmark", "the learning benchmark: record, train, evaluate, report"),
)
# Commands that run lerobot's scripts or open lerobot datasets (the video backend matters).
LEROBOT_COMMANDS = frozenset(
    {
        "teleop",
        "record",
        "replay",
        "train",
        "eval",
        "demo",
        "benchmark",
        "keep-successful",
        "burn-in",
    }
)

USER_ERRORS: tuple[type[BaseException], ...] = (
    DexHandUserError,
    ValueError,
    FileNotFoundError,
    FileExistsError,
    IsADirectoryError,
    NotADirectoryError,
    PermissionError,
    ConnectionError,
)
DEBUG_FLAG = "--debug"
VERBOSE_FLAG = "--verbose"  # lerobot's config dump at the start of each script, kept


def add_command(
    sub: argparse._SubParsersAction, name: str, description: str
) -> argparse.ArgumentParser:
    """The parser of subcommand ``name``, its one-line help the one listed in :data:`COMMANDS`."""
    help_text = next(text for command, _, text in COMMANDS if command == name)
    return sub.add_parser(name, help=help_text, description=description)


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dexhand", description=__doc__.splitlines()[0])
    parser.add_argument(
        DEBUG_FLAG, action="store_true", help="show the traceback of an error (any position)"
    )
    parser.add_argument(
        VERBOSE_FLAG, action="store_true", help="keep lerobot's config dump (any position)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = argv[0] if argv and not argv[0].startswith("-") else None
    for name, module, help_text in COMMANDS:
        if wanted is not None and wanted != name:
            sub.add_parser(name, help=help_text)
            continue
        importlib.import_module(f"dexhand.lerobot_ext.commands.{module}").register(sub)
    return parser


class _TorchcodecFallbackFilter(logging.Filter):
    """Drops lerobot's "falling back to 'pyav'" warnings once the backend is chosen."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "torchcodec" not in record.getMessage()


def _mark_torchcodec_absent() -> None:
    """torchcodec marked absent in ``sys.modules`` (``importlib.util.find_spec`` then finds
    none). Hugging Face ``datasets`` decides at its import whether torchcodec exists (config
    ``TORCHCODEC_AVAILABLE``); imported already with it True, it would import
    ``torchcodec.decoders`` when saving image and video episodes, so it is told too."""
    for name in [m for m in sys.modules if m.split(".")[0] == "torchcodec"]:
        del sys.modules[name]
    sys.modules["torchcodec"] = None  # type: ignore[assignment]  # import: absent
    config = sys.modules.get("datasets.config")
    if config is not None:
        config.TORCHCODEC_AVAILABLE = False  # type: ignore[attr-defined]


def _ffmpeg_present() -> bool:
    """Whether FFmpeg's shared libraries are to be found: torchcodec loads them, and without
    them its import fails only after importing torch (2-3 s of every lerobot command)."""
    if ctypes.util.find_library("avutil"):
        return True
    return any(Path(sys.prefix, "lib").glob("libavutil.so*"))


def choose_video_backend() -> str:
    """``"torchcodec"`` if it loads, else ``"pyav"``, decided once and quietly.

    When torchcodec is installed but cannot load (no FFmpeg libraries, or its loader fails),
    it is marked absent (:func:`_mark_torchcodec_absent`), so lerobot's probe
    (``importlib.util.find_spec``) sees no torchcodec and picks PyAV without trying the
    loader again; its one-line "falling back" warning is filtered.
    """
    if sys.modules.get("torchcodec", False) is None or not importlib.util.find_spec("torchcodec"):
        backend = "pyav"
    elif not _ffmpeg_present():
        _mark_torchcodec_absent()
        backend = "pyav"
    else:
        try:
            importlib.import_module("torchcodec")
            return "torchcodec"
        except (ImportError, OSError, RuntimeError):
            _mark_torchcodec_absent()
            backend = "pyav"
    logger = logging.getLogger("lerobot.utils.import_utils")
    if not any(isinstance(f, _TorchcodecFallbackFilter) for f in logger.filters):
        logger.addFilter(_TorchcodecFallbackFilter())
    return backend


def one_line(err: BaseException) -> str:
    """The error's message on one line (its type name when it has none).

    A draccus error ("Couldn't instantiate class X using the given arguments") keeps the
    reason it wraps (the config's own check, e.g. "control_hz must be a positive number").
    """
    if isinstance(err, OSError) and err.strerror and err.filename:  # not "[Errno 17] ..."
        return f"{err.strerror}: {err.filename}"
    text = " ".join(str(err).split()) or type(err).__name__
    draccus_utils = sys.modules.get("draccus.utils")
    if draccus_utils is not None and isinstance(err, draccus_utils.ParsingError):
        cause = err.__cause__ or err.__context__
        while cause is not None and not isinstance(cause, draccus_utils.ParsingError):
            reason = " ".join(str(cause).split())
            if reason and reason not in text:
                return f"{text.rstrip('.')}: {reason}"
            cause = cause.__cause__ or cause.__context__
    return text


def is_user_error(err: BaseException) -> bool:
    """Whether ``err`` is reported as one line (see the module docstring)."""
    if isinstance(err, SystemExit):
        return isinstance(err.code, str)
    draccus_utils = sys.modules.get("draccus.utils")  # only loaded by the lerobot commands
    if draccus_utils is not None and isinstance(err, draccus_utils.ParsingError):
        return True
    return isinstance(err, USER_ERRORS)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = DEBUG_FLAG in argv or os.environ.get("DEXHAND_DEBUG", "") not in ("", "0")
    if VERBOSE_FLAG in argv:
        os.environ["DEXHAND_VERBOSE"] = "1"  # read by pipeline_common.run_lerobot
    argv = [a for a in argv if a not in (DEBUG_FLAG, VERBOSE_FLAG)]
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    if args.command in LEROBOT_COMMANDS:
        choose_video_backend()
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BaseException as err:  # noqa: BLE001  (user errors are reported, the rest re-raised)
        if not is_user_error(err):
            raise
        if debug:
            traceback.print_exc()
        prefix = f"dexhand {args.command}: "
        text = one_line(err).removeprefix(prefix)  # some messages name the command already
        print(f"{prefix}error: {text}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
