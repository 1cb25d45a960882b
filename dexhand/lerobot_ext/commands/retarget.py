"""``dexhand retarget --input KP.npy --output Q.npy [--config YAML]``: keypoints to joint angles.

Input: (T, 21, 3) human keypoints in metres, MediaPipe order, any rigid frame (NaN rows: hand
not detected; the previous solution is held). Output: ``Q.npy`` (T, 16) joint angles in
degrees in the SPEC's joint order (servo IDs 1..16), and ``Q.npy.json`` with ``joints``,
``ms_per_frame`` (each frame's solve time), ``evaluations`` (objective evaluations per frame),
``pinch`` (the pinching finger per frame or null), ``alpha`` and the settings used.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dexhand.errors import OptionError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "retarget",
        help="retarget human keypoints to robot joint angles",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--input", required=True, type=Path, help="keypoints .npy, (T, 21, 3) metres")
    p.add_argument("--output", required=True, type=Path, help="joint angles .npy, (T, 16) deg")
    p.add_argument("--config", type=Path, default=None, help="retarget YAML (default: packaged)")
    p.add_argument("--hand-config", type=Path, default=None, help="hand YAML (default: packaged)")
    p.add_argument("--hand", choices=("right", "left"), default="right")
    p.add_argument("--alpha", type=float, default=None, help="override the hand-size scale")
    p.add_argument(
        "--filter",
        default="none",
        help="filter on the human keypoints first: none, lowpass[:alpha=..], one_euro[:...]",
    )
    p.add_argument(
        "--no-hand-check",
        action="store_true",
        help="skip the chirality check (keypoints that look like the other hand than --hand)",
    )
    p.add_argument(
        "--calibrate",
        action="store_true",
        help="fix the human hand size from the whole file (default: the first frames)",
    )
    p.set_defaults(func=run)


def retarget_sequence(
    kp: np.ndarray,
    retargeter,
    hand: str = "right",
    filt=None,
) -> tuple[np.ndarray, dict]:
    """Retarget every frame; returns (T, 16) degrees and per-frame statistics."""
    q = np.zeros((len(kp), len(retargeter.joint_names)))
    stats: dict[str, list] = {"ms_per_frame": [], "evaluations": [], "pinch": [], "detected": []}
    for t, frame in enumerate(kp):
        if filt is not None:
            frame = filt(frame)
        q[t] = retargeter.retarget_deg(frame, hand)
        info = retargeter.info
        stats["ms_per_frame"].append(round(info.ms, 4))
        stats["evaluations"].append(info.evaluations)
        stats["pinch"].append(info.pinch)
        stats["detected"].append(info.detected)
    return q, stats


def run(args: argparse.Namespace) -> int:
    from dexhand.robots.model.hand_config import load_hand_config
    from dexhand.teleop.keypoints import load_keypoints
    from dexhand.teleop.retarget.config import load_retarget_config
    from dexhand.teleop.retarget.retargeter import (
        ChiralityError,
        HandInputError,
        Retargeter,
        check_keypoints,
    )

    if args.output.suffix != ".npy":  # np.save would write OUTPUT.npy, not the name printed
        raise OptionError(f"--output must end in .npy, got {args.output}")
    kp, _ = load_keypoints(args.input)  # errors name the file (user errors: see cli.py)
    cfg = load_retarget_config(args.config)
    if args.alpha is not None:
        cfg.alpha = args.alpha
        cfg.validate("--alpha")
    hand_cfg = load_hand_config(args.hand_config) if args.hand_config else None
    filt = None
    if args.filter and args.filter != "none":
        from dexhand.teleop.filters import make_filter

        filt = make_filter(args.filter)
    try:
        check_keypoints(kp, args.hand, str(args.input))
    except ChiralityError as err:
        if not args.no_hand_check:
            raise ChiralityError(f"{err} (or --no-hand-check to retarget anyway)") from err
    rt = Retargeter(cfg, hand_cfg)
    if args.calibrate:
        try:
            rt.calibrate(kp)
        except ValueError as err:
            raise HandInputError(f"{args.input}: {err}") from err
    q, stats = retarget_sequence(kp, rt, args.hand, filt)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    np.save(args.output, q)
    meta = {
        "joints": rt.joint_names,
        "units": "deg",
        "input": str(args.input),
        "hand": args.hand,
        "filter": args.filter,
        "alpha": rt.info.alpha,
        "human_size_m": rt.human_size(),
        "failures": rt.info.failures,
        "timeouts": rt.info.timeouts,
        **stats,
        "config": cfg.to_dict(),
    }
    Path(f"{args.output}.json").write_text(json.dumps(meta, indent=1))
    ms = np.asarray(stats["ms_per_frame"])
    lost = len(q) - int(np.sum(stats["detected"]))
    print(
        f"retargeted {len(q)} frames to {args.output}: median {np.median(ms):.3f} ms/frame, "
        f"{np.mean(stats['evaluations']):.1f} evaluations/frame, alpha {rt.info.alpha:.3f}"
        + (f"; {lost} frames without a hand held the previous pose" if lost else "")
    )
    return 0
