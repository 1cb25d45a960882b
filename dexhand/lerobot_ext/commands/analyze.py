"""``dexhand analyze workspace``: the paper's kinematic analysis as a command."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from tqdm import tqdm

from dexhand.errors import DexHandUserError
from dexhand.robots.analysis.report import write_reports
from dexhand.robots.analysis.workspace import WorkspaceParams, analysis_chains, analyze
from dexhand.robots.model.hand_config import load_hand_config


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("analyze", help="the paper's kinematic analysis")
    actions = parser.add_subparsers(dest="action", required=True)
    ws = actions.add_parser("workspace", help="Monte Carlo workspace, volumes, SLI, voids")
    ws.add_argument("--samples", type=int, default=1_000_000)
    ws.add_argument("--seed", type=int, default=0)
    ws.add_argument("--out", type=Path, default=Path("outputs/analysis"))
    ws.add_argument("--table", choices=("convention", "literal"), default="convention")
    ws.add_argument("--config", type=Path, default=None, help="hand YAML (default: packaged)")
    ws.add_argument("--voxel-mm", type=float, default=WorkspaceParams.voxel_mm)
    ws.add_argument("--alpha-mm", type=float, default=WorkspaceParams.alpha_mm)
    ws.add_argument(
        "--alpha-points",
        type=int,
        default=WorkspaceParams.alpha_points,
        help="random subset of the cloud the alpha shape is built on",
    )
    ws.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    ws.set_defaults(func=run)


def check_options(args: argparse.Namespace) -> None:
    """Options out of range are a :class:`DexHandUserError` naming the option."""
    checks = [
        ("--samples", args.samples, args.samples >= 1000, "at least 1000"),
        ("--voxel-mm", args.voxel_mm, 0 < args.voxel_mm <= 100, "in (0, 100] mm"),
        ("--alpha-mm", args.alpha_mm, 0 < args.alpha_mm <= 1000, "in (0, 1000] mm"),
        ("--alpha-points", args.alpha_points, args.alpha_points >= 100, "at least 100"),
        ("--seed", args.seed, args.seed >= 0, "at least 0"),
    ]
    for option, value, ok, allowed in checks:
        if not ok:  # NaN fails every comparison, so it lands here too
            raise DexHandUserError(f"{option} must be {allowed}, got {value}")


def run(args: argparse.Namespace) -> int:
    check_options(args)
    config = load_hand_config(args.config, convention=args.table)
    params = WorkspaceParams(
        samples=args.samples,
        seed=args.seed,
        voxel_mm=args.voxel_mm,
        alpha_mm=args.alpha_mm,
        alpha_points=args.alpha_points,
    )
    start = time.perf_counter()
    total = params.samples * len(analysis_chains(config))
    with tqdm(total=total, unit="sample", unit_scale=True, desc="workspace") as bar:
        results = analyze(config, params, progress=bar.update)
    try:
        write_reports(config, results, params, args.out, plots=not args.no_plots)
    except OSError as err:
        raise DexHandUserError(
            f"cannot write the reports to {args.out}: {err.strerror or err}; choose another --out"
        ) from err
    print((args.out / "workspace.md").read_text())
    print(
        f"wrote {args.out}/workspace.json, workspace.md and figures "
        f"in {time.perf_counter() - start:.1f} s"
    )
    return 0
