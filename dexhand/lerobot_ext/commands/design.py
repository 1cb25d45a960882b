"""``dexhand design optimize|report``: search the palm layout on human motion; compare designs.

``dexhand design optimize --out FILE.yaml [--seed S] [--minutes M] [--link-lengths]
[--joint-zeros]`` runs SciPy's differential evolution (:mod:`dexhand.design.optimize`) for
``M`` minutes (default 5 on a CPU) and writes the best hand config found; ``FILE.yaml.json``
holds the search's summary and every objective term of the default and of the design.
``dexhand design report --config FILE.yaml --out DIR`` writes ``DIR/design.json``,
``DIR/design.md`` and figures comparing the design with the packaged default
(:mod:`dexhand.design.report`).

The shared video's keypoints are tracked once (MediaPipe) and cached in
``outputs/keypoints/human_hand_video.npy``; ``--keypoints`` names another file, and
``--no-video`` uses the synthetic hands only.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from dexhand.design.optimize import DEFAULT_MINUTES, KEYPOINTS_CACHE


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("design", help="optimise the hand's design from human motion")
    actions = parser.add_subparsers(dest="action", required=True)
    opt = actions.add_parser("optimize", help="search the palm layout, write a hand YAML")
    opt.add_argument("--out", type=Path, required=True, help="hand YAML to write")
    opt.add_argument("--seed", type=int, default=0)
    opt.add_argument(
        "--minutes", type=float, default=DEFAULT_MINUTES, help="time budget (default %(default)s)"
    )
    opt.add_argument("--max-evals", type=int, default=None, help="stop after this many designs")
    opt.add_argument(
        "--link-lengths", action="store_true", help="also search link lengths (+-15 %%)"
    )
    opt.add_argument(
        "--joint-zeros",
        action="store_true",
        help="also search the mounting angle of the thumb's cmc_rot and ip links (+-30 deg)",
    )
    opt.add_argument(
        "--start", type=Path, default=None, help="a design YAML to continue from (an earlier --out)"
    )
    _recording_options(opt)
    opt.set_defaults(func=run_optimize)
    rep = actions.add_parser("report", help="compare a hand YAML with the packaged default")
    rep.add_argument("--config", type=Path, required=True, help="the design's hand YAML")
    rep.add_argument("--out", type=Path, required=True, help="folder for design.json/.md")
    rep.add_argument("--samples", type=int, default=200_000, help="workspace samples per chain")
    rep.add_argument("--no-plots", action="store_true")
    _recording_options(rep)
    rep.set_defaults(func=run_report)


def _recording_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--keypoints", type=Path, default=None, help=f"video keypoints (default {KEYPOINTS_CACHE})"
    )
    parser.add_argument("--no-video", action="store_true", help="synthetic hands only")


def _video(args: argparse.Namespace) -> np.ndarray | None:
    from dexhand.design.optimize import video_keypoints
    from dexhand.teleop.keypoints import load_keypoints

    if args.no_video:
        return None
    if args.keypoints is not None:
        return np.asarray(load_keypoints(args.keypoints)[0], float)
    return video_keypoints()


def _fail(err: Exception) -> int:
    print(f"dexhand design: {err}", file=sys.stderr)
    return 2


def run_optimize(args: argparse.Namespace) -> int:
    from dexhand.design.optimize import search, training_motions
    from dexhand.design.space import write_design
    from dexhand.robots.model.hand_config import load_hand_config

    try:
        if args.out.suffix not in (".yaml", ".yml"):
            raise ValueError(f"--out must name a .yaml file, got {args.out}")
        motions = training_motions(_video(args), seed=args.seed)
        result = search(
            motions,
            seed=args.seed,
            minutes=args.minutes,
            max_evals=args.max_evals,
            link_lengths=args.link_lengths,
            joint_zeros=args.joint_zeros,
            start_from=None if args.start is None else load_hand_config(args.start),
        )
    except (OSError, ValueError) as err:
        return _fail(err)
    summary = result.summary()
    header = "\n".join(
        [
            "A DexHand design written by `dexhand design optimize` (see dexhand/design/).",
            "Everything but the palm layout (and, with --link-lengths / --joint-zeros, the link",
            "lengths / the thumb links' mounting angles) is the packaged default's: joint names,",
            "order, limits and servo IDs are unchanged.",
            "",
            *(f"{k}: {v}" for k, v in summary.items() if k != "variables"),
            "variables: " + ", ".join(f"{k}={v}" for k, v in summary["variables"].items()),
        ]
    )
    write_design(result.space.raw(result.best.x), args.out, header)
    sidecar = {
        **summary,
        "default_variables": result.space.describe(result.default.x),
        "score_terms": {"default": result.default.score, "design": result.best.score},
        "metrics": {"default": result.default.metrics, "design": result.best.metrics},
        "history": result.history,
    }
    Path(f"{args.out}.json").write_text(json.dumps(sidecar, indent=1, default=float))
    print(format_terms(result.default.score, result.best.score))
    print(
        f"wrote {args.out} after {summary['evaluations']} designs in {summary['seconds']:.0f} s "
        f"({summary['stopped']}); score {summary['score_default']} -> {summary['score_best']}"
    )
    return 0


def format_terms(before: dict[str, float], after: dict[str, float]) -> str:
    lines = [f"{'objective term (weighted)':28s} {'default':>9s} {'design':>9s}"]
    lines += [f"{k:28s} {before[k]:9.3f} {after[k]:9.3f}" for k in before]
    return "\n".join(lines)


def run_report(args: argparse.Namespace) -> int:
    from dexhand.design.optimize import video_labels
    from dexhand.design.report import write_report
    from dexhand.design.space import read_variables
    from dexhand.robots.model.hand_config import load_hand_config

    try:
        if args.samples < 1000:
            raise ValueError(f"--samples must be at least 1000, got {args.samples}")
        design = load_hand_config(args.config)
        keypoints = _video(args)
        variables: dict[str, Any] = {
            "default": read_variables(load_hand_config()),
            "design": read_variables(design),
        }
        labels = video_labels() if keypoints is not None else None
        write_report(
            args.config, args.out, keypoints, labels, args.samples, not args.no_plots, variables
        )
    except (OSError, ValueError) as err:
        return _fail(err)
    print((args.out / "design.md").read_text())
    print(f"wrote {args.out}/design.json and design.md")
    return 0
