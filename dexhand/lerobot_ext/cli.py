"""The ``dexhand`` command: thin subcommands with the project's defaults.

Each subcommand lives in its own module under ``dexhand.lerobot_ext.commands`` exposing
``register(subparsers)``, which adds an argparse parser whose ``func`` runs it. Only the
module of the command being run is imported, so ``dexhand --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# (subcommand, module under dexhand.lerobot_ext.commands, one-line help)
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("model", "model", "export the hand as URDF or MJCF"),
    ("analyze", "analyze", "the paper's kinematic analysis (workspace, SLI, continuity)"),
    ("emulate", "emulate", "serve an emulated 16-servo bus on a pseudo-terminal"),
    ("track", "track", "MediaPipe hand keypoints from a video file"),
    ("retarget", "retarget", "retarget human keypoints to robot joint angles"),
    ("teleop", "teleop", "live gesture teleoperation of the sim or real hand"),
    ("record", "record", "record teleoperated episodes into a LeRobot dataset"),
    ("replay", "replay", "replay a recorded episode on the sim or real hand"),
    ("train", "train", "train a policy with lerobot-train and the project's presets"),
    ("eval", "evaluate", "evaluate a policy in the simulated task suite"),
    ("demo", "demo", "the embedded end-to-end demo"),
)


def add_command(
    sub: argparse._SubParsersAction, name: str, description: str
) -> argparse.ArgumentParser:
    """The parser of subcommand ``name``, its one-line help the one listed in :data:`COMMANDS`."""
    help_text = next(text for command, _, text in COMMANDS if command == name)
    return sub.add_parser(name, help=help_text, description=description)


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dexhand", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = argv[0] if argv and not argv[0].startswith("-") else None
    for name, module, help_text in COMMANDS:
        if wanted is not None and wanted != name:
            sub.add_parser(name, help=help_text)
            continue
        importlib.import_module(f"dexhand.lerobot_ext.commands.{module}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
