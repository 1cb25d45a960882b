"""``dexhand demo``: the README's main job on embedded defaults (no hardware, no network).

Stage 1 (this module so far): the paper's kinematic analysis, printed as a table.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from tqdm import tqdm

from dexhand.robots.hand_config import load_hand_config
from dexhand.robots.workspace import WorkspaceParams, analysis_chains, analyze
from dexhand.robots.workspace_report import write_reports


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("demo", help="the embedded end-to-end demo")
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"))
    parser.add_argument("--samples", type=int, default=1_000_000, help="analysis samples")
    parser.set_defaults(func=run)


def run_analysis(out: Path, samples: int) -> str:
    """Run the kinematic analysis into ``out/analysis`` and return its Markdown table."""
    config = load_hand_config()
    params = WorkspaceParams(samples=samples, seed=0)
    total = samples * len(analysis_chains(config))
    with tqdm(total=total, unit="sample", unit_scale=True, desc="kinematic analysis") as bar:
        results = analyze(config, params, progress=bar.update)
    write_reports(config, results, params, out / "analysis", plots=True)
    return (out / "analysis" / "workspace.md").read_text()


def run(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    print(run_analysis(args.out, args.samples))
    print(f"demo finished in {time.perf_counter() - start:.1f} s; outputs in {args.out}")
    return 0
