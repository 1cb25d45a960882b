"""``dexhand benchmark learning``: record, train and evaluate every policy on the object tasks.

``dexhand benchmark learning --preset cpu|gpu --out DIR`` records expert (and gesture-teleop)
demonstrations on ``dexhand_sim`` with a camera, trains ``dexbc``, ACT and Diffusion Policy with
``lerobot-train``, evaluates each with ``lerobot-eval`` on held-out seeds beside the scripted
expert and the blind baseline, and writes ``DIR/learning.json``, ``DIR/learning.md`` and plots
(:mod:`dexhand.lerobot_ext.learning`). The ``cpu`` preset takes about 35 minutes on 2 cores; a
rerun with the same ``--out`` continues where the last one stopped.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dexhand.lerobot_ext.cli import add_command
from dexhand.lerobot_ext.commands.pipeline_common import offline_defaults


def register(sub: argparse._SubParsersAction) -> None:
    parser = add_command(sub, "benchmark", __doc__.splitlines()[0])
    kinds = parser.add_subparsers(dest="kind", required=True, metavar="KIND")
    learning = kinds.add_parser("learning", help="the learning benchmark (learning.json/md)")
    learning.add_argument("--preset", default="cpu", help="cpu (2 cores, ~35 min), gpu, smoke")
    learning.add_argument("--out", type=Path, default=Path("outputs/bench_learning"))
    learning.add_argument("--device", default=None, help="torch device (preset's: cpu / cuda)")
    learning.add_argument("--demos", type=int, default=None, help="expert demos per task")
    learning.add_argument("--eval-episodes", type=int, default=None, help="per task and policy")
    learning.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dexhand.lerobot_ext.learning.benchmark import run_benchmark
    from dexhand.lerobot_ext.learning.presets import get_preset

    offline_defaults()
    preset = get_preset(args.preset)
    changes = {
        "device": args.device,
        "demos": args.demos,
        "eval_episodes": args.eval_episodes,
    }
    changes = {k: v for k, v in changes.items() if v is not None}
    if "demos" in changes:  # the curve keeps its points that still fit
        points = tuple(n for n in preset.curve_demos if n < changes["demos"])
        changes["curve_demos"] = (*points, changes["demos"])
    preset = preset.with_overrides(**changes)

    def say(text: str) -> None:
        print(text, file=sys.__stdout__, flush=True)

    result = run_benchmark(preset, args.out, say)
    from dexhand.lerobot_ext.learning.report import markdown

    say(markdown(result))
    say(f"results: {args.out / 'learning.json'}")
    return 0
