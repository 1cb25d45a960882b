"""Gesture benchmark: per handshape, the share of frames with the right robot pinch (or none).

A frame's *robot pinch* is the finger whose robot thumb gap (forward kinematics of the
retargeted joints) is below ``CLOSED_MM``, the smallest if several, else none; the *right*
one is the pinch a person calls the human handshape (``synthetic_hand.PINCH_LABEL``; on the
video, the hand labels). Three sets, each with a confusion table (rows: handshape and its
label, columns: the robot pinch, cells: share of that row's frames):

- ``synthetic``: ``SEEDS`` seeded hands (``SyntheticHand(seed)``, sizes and poses varied),
  every gesture and handshape, 2 mm keypoint noise. Each sample is retargeted as a person
  would arrive at it: a fresh retargeter (hand size calibrated on that hand's open hand),
  two open-hand frames, then ``HOLD`` frames of the handshape (fresh noise each); the last
  ``SCORED`` frames count.
- ``synthetic_tracked``: the same with the folded fingers less folded, as the tracker
  reports them (``synthetic_handshapes.tracked_keypoints``).
- ``video``: the labelled frames of ``../shared/data/human_hand_video.mp4``
  (``configs/retarget/human_hand_video_labels.yaml``; the thumb-to-pinky pinch has no robot
  counterpart: none is right), the whole video retargeted once; keypoints from
  bench_retarget's cache (``dexhand track`` if missing).
- ``asl_dev``: real people's hands, the ASL digit photos of ``../shared/data/asl_dev``
  (:mod:`dexhand.teleop.asl_photos`: each photo held ``photos.HOLD`` frames, tracked as one
  shuffled stream, keypoints cached in ``outputs/cache`` and re-tracked when the photos or the
  tracker change; retargeted as ``dexhand retarget --calibrate`` would); a photo's robot pinch
  is the finger within 20 mm of the thumb when no other is. Rows ``asl_<digit>``.

The tables are printed to stderr; ``run()`` returns the numbers.
"""

from __future__ import annotations

import sys

import numpy as np
import yaml

from benchmarks.bench_retarget import CLOSED_MM, LABELS, real_keypoints

SEEDS = 40
HOLD = 8
SCORED = 5
NOISE_M = 0.002
COLUMNS = ("index", "middle", "ring", "none")


def _config():
    from dexhand.teleop.retarget.config import load_retarget_config

    cfg = load_retarget_config()
    cfg.max_time_ms = 1e4  # correctness, not speed: a loaded machine must not cut solves short
    return cfg


def robot_pinches(q: np.ndarray, rt) -> list[str]:
    """Robot pinch per frame of ``q`` (T, 16): the closed finger with the smallest gap."""
    from dexhand.teleop.retarget.metrics import thumb_gaps_mm

    gaps = thumb_gaps_mm(np.atleast_2d(q), rt)
    names = list(gaps)
    g = np.stack([gaps[f] for f in names], axis=-1)
    best = np.argmin(g, axis=-1)
    return [names[b] if g[t, b] < CLOSED_MM else "none" for t, b in enumerate(best)]


def _sample(rt, hand, gesture: str, tracked: bool, rng: np.random.Generator) -> list[str]:
    from dexhand.people.synthetic_handshapes import tracked_keypoints

    uncurl = (0.7, 1.0) if tracked else (1.0, 1.0)
    base = tracked_keypoints(hand, gesture, rng, noise_m=0.0, uncurl=uncurl)
    rt.reset()
    rt.calibrate(hand.keypoints("open")[None])
    for _ in range(2):
        rt.retarget(hand.keypoints("open") + rng.normal(0.0, NOISE_M, (21, 3)))
    q = [rt.retarget(base + rng.normal(0.0, NOISE_M, (21, 3))) for _ in range(HOLD)]
    return robot_pinches(np.array(q[-SCORED:]), rt)


def synthetic_set(tracked: bool, seeds: int = SEEDS, cfg=None) -> dict[str, list[str]]:
    """Robot pinch of every scored frame, per gesture/handshape, over ``seeds`` hands."""
    from dexhand.people.synthetic_hand import GESTURES, HANDSHAPES, SyntheticHand
    from dexhand.teleop.retarget.retargeter import Retargeter

    rt = Retargeter(cfg if cfg is not None else _config())
    out: dict[str, list[str]] = {g: [] for g in GESTURES + HANDSHAPES}
    for seed in range(seeds):
        hand = SyntheticHand(seed=seed)
        rng = np.random.default_rng([seed, 1 + tracked])
        for g in out:
            out[g] += _sample(rt, hand, g, tracked, rng)
    return out


def video_set(kp: np.ndarray, cfg=None) -> tuple[dict[str, list[str]], dict[str, str]]:
    """Robot pinch of the labelled frames, per label range kind, and each row's label."""
    from dexhand.teleop.retarget.retargeter import Retargeter

    labels = yaml.safe_load(LABELS.read_text())
    rt = Retargeter(cfg if cfg is not None else _config())
    rt.calibrate(kp)
    pred = robot_pinches(np.array([rt.retarget(k) for k in kp]), rt)
    rows: dict[str, list[int]] = {
        f"pinch_{f}": list(range(a, b + 1)) for f, (a, b) in labels["pinches"].items()
    }
    rows["open"] = [t for a, b in labels["open"] for t in range(a, b + 1)]
    rows["fist"] = [t for a, b in labels["fist"] for t in range(a, b + 1)]
    a, b = labels["pinky_pinch"]
    rows["pinch_pinky"] = list(range(a, b + 1))
    truth = {r: r.removeprefix("pinch_") if r != "pinch_pinky" else "none" for r in rows}
    truth["open"] = truth["fist"] = "none"
    return {r: [pred[t] for t in ts] for r, ts in rows.items()}, truth


def confusion(preds: dict[str, list[str]], truth: dict[str, str]) -> dict:
    """Per row: its label, frame count, share right and the share of each robot pinch."""
    out = {}
    for row, p in preds.items():
        n = len(p)
        shares = {c: round(sum(x == c for x in p) / n, 3) for c in COLUMNS}
        out[row] = {"label": truth[row], "frames": n, "right": shares[truth[row]], **shares}
    return out


def table(title: str, conf: dict) -> str:
    """The confusion table as fixed-width text (rows: handshape (label), columns: robot)."""
    cols = (*COLUMNS, "several") if any("several" in r for r in conf.values()) else COLUMNS
    head = f"{'handshape (label)':32s}" + "".join(f"{c:>8s}" for c in cols) + "   right"
    lines = [title, head]
    for row, r in conf.items():
        name = f"{row} ({r['label']})"
        lines.append(f"{name:32s}" + "".join(f"{r[c]:8.3f}" for c in cols) + f"{r['right']:8.3f}")
    return "\n".join(lines)


def _truth() -> dict[str, str]:
    from dexhand.people.synthetic_hand import PINCH_LABEL

    return {g: (f or "none") for g, f in PINCH_LABEL.items()}


def run(seeds: int = SEEDS) -> dict:
    result: dict = {"seeds": seeds, "hold_frames": HOLD, "scored_frames": SCORED,
                    "noise_m": NOISE_M, "closed_mm": CLOSED_MM}  # fmt: skip
    for name, tracked in (("synthetic", False), ("synthetic_tracked", True)):
        conf = confusion(synthetic_set(tracked, seeds), _truth())
        result[name] = conf
        result[f"{name}_worst_right"] = min(r["right"] for r in conf.values())
        print(table(name, conf), file=sys.stderr)
    kp = real_keypoints()
    if kp is None:
        result["video"] = {"skipped": "no keypoints and no video"}
    else:
        preds, truth = video_set(kp)
        result["video"] = confusion(preds, truth)
        print(table("video", result["video"]), file=sys.stderr)
    result["asl_dev"] = asl_set()
    if "skipped" not in result["asl_dev"]:
        print(table("asl_dev (real photos)", result["asl_dev"]), file=sys.stderr)
        result["asl_dev_worst_right"] = min(r["right"] for r in result["asl_dev"].values())
    return result


def asl_set(cfg=None) -> dict:
    """The ASL development photos' confusion table (rows ``asl_<digit>``), or why skipped."""
    from dexhand.teleop import asl_photos

    if not asl_photos.ASL_DEV.is_dir():
        return {"skipped": f"no photos at {asl_photos.ASL_DEV}"}
    paths, digits = asl_photos.photo_set()
    kp = asl_photos.tracked(paths)
    pred = asl_photos.robot_pinches(kp, cfg if cfg is not None else _config())
    conf = asl_photos.confusion(pred, digits)
    return {row: r | {"frames": r["photos"]} for row, r in conf.items()}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
