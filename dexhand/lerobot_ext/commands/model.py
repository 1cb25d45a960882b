"""``dexhand model export --format urdf|mjcf --out FILE``."""

from __future__ import annotations

import argparse
from pathlib import Path

from dexhand.errors import DexHandUserError
from dexhand.robots.model.hand_config import load_hand_config


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("model", help="export the hand as URDF or MJCF")
    actions = parser.add_subparsers(dest="action", required=True)
    export = actions.add_parser("export", help="write the URDF or MJCF generated from the config")
    export.add_argument("--format", choices=("urdf", "mjcf"), required=True)
    export.add_argument("--out", type=Path, required=True)
    export.add_argument("--config", type=Path, default=None, help="hand YAML (default: packaged)")
    export.add_argument("--table", choices=("convention", "literal"), default=None)
    export.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    config = load_hand_config(args.config, convention=args.table)
    from dexhand.robots.model.export import build_mjcf, build_urdf  # mujoco: only when it exports

    text = build_urdf(config) if args.format == "urdf" else build_mjcf(config)
    write_output(args.out, text)
    print(f"wrote {args.format.upper()} ({len(config.joint_names)} joints) to {args.out}")
    return 0


def write_output(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` (parents made); a path that cannot be written is a user error."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    except OSError as err:
        raise DexHandUserError(
            f"cannot write {path}: {err.strerror or err}; choose another --out"
        ) from err
