"""``dexhand track --video FILE --output KP.npy [--hand right|left]``: MediaPipe keypoints.

Writes ``KP.npy``, (T, 21, 3) float metres in MediaPipe order (MediaPipe's metric world
frame; NaN rows where no hand was detected), and ``KP.npy.json`` with ``fps``, ``hand``,
``model_complexity``, ``detected`` (per frame), ``confidence``, ``labels`` (MediaPipe's
handedness corrected for mirroring), ``ms_per_frame`` (tracking time), ``capture_ms``,
``timestamps`` and ``detection_rate``. On Ctrl-C the frames processed so far are written.

A video that ends before the frame count its container declares (a file cut short, a damaged
stream; more than 1 % short, as some containers only estimate the count) is an error (exit 2):
the frames read are written, ``frames_expected`` and ``undecoded_frames`` say how many are
missing, and the message says so, instead of reporting success on the part that could be read.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dexhand.errors import DexHandUserError
from dexhand.teleop.tracking import check_video, track_video, write_keypoints


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("track", help="MediaPipe hand keypoints from a video file",
                              description=__doc__.splitlines()[0])  # fmt: skip
    p.add_argument("--video", required=True, type=Path, help="input video file")
    p.add_argument("--output", required=True, type=Path, help="output keypoints .npy")
    p.add_argument("--hand", choices=("right", "left"), default="right")
    p.add_argument("--model-complexity", type=int, choices=(0, 1), default=1)
    p.add_argument("--mirrored", action="store_true",
                   help="the video is horizontally mirrored (a selfie preview)")  # fmt: skip
    p.add_argument("--max-frames", type=int, default=None, help="stop after N frames")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.output.suffix != ".npy":
        raise DexHandUserError(f"--output must end in .npy, got {args.output}")
    if args.max_frames is not None and args.max_frames < 1:
        raise DexHandUserError(f"--max-frames must be at least 1, got {args.max_frames}")
    check_video(args.video)
    start = time.perf_counter()
    kp, meta = track_video(args.video, args.hand, args.model_complexity, args.mirrored,
                           args.max_frames, progress=not args.quiet)  # fmt: skip
    side = write_keypoints(args.output, kp, meta)
    wall = time.perf_counter() - start
    if meta["undecoded_frames"] > 1 + 0.01 * meta["frames_expected"]:  # counts estimated
        raise DexHandUserError(
            f"decoded only {meta['frames']} of the {meta['frames_expected']} frames of "
            f"{args.video} (a truncated or damaged file?); wrote the keypoints of those "
            f"{meta['frames']} to {args.output}; re-copy or re-encode the video"
        )
    print(f"{meta['frames']} frames, hand detected in {100 * meta['detection_rate']:.1f} %, "
          f"MediaPipe {meta['median_ms_per_frame'] or 0:.1f} ms/frame (median), {wall:.1f} s; "
          f"wrote {args.output} and {side}")  # fmt: skip
    return 130 if meta.get("interrupted") else 0
