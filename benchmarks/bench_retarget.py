"""Retargeting benchmark: speed on one core, accuracy, jitter and pinch success.

Real keypoints: ``outputs/keypoints/human_hand_video.npy`` (``dexhand track`` on
``../shared/data/human_hand_video.mp4``; made here if missing and the video is present), with
the hand-labelled gesture ranges of ``configs/retarget/human_hand_video_labels.yaml``. That
file is a git-ignored cache that this benchmark keeps (it times the retargeter, not the
tracker; delete the file to re-track). The tests never read it: they track the video
themselves (``tracked_hand_video`` in tests/conftest.py).
Synthetic keypoints: :class:`dexhand.people.synthetic_hand.SyntheticHand` sequences.

Timing: the process is pinned to one core; ``ms`` is wall time per frame, ``cpu_ms`` this
thread's CPU time (less sensitive to other processes on a shared machine). Each sequence is
timed ``PASSES`` times with fresh retargeters and the pass with the lowest median is kept;
``calibration_ms`` (a fixed pure-Python loop, about 10 ms on an idle core of this machine)
and ``loadavg`` show how loaded the machine was: compare timings only within one run.

Fingertip error: mean over frames and the four chains of || alpha v_H - v_R || for the
fingertip-to-palm vectors, in mm of the robot hand. "Filtered": the human keypoints pass a
filter (teleop/filters.py) before retargeting, and the error is against the unfiltered
human vectors (so filter lag counts as error).
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
KEYPOINTS = REPO / "outputs" / "keypoints" / "human_hand_video.npy"
VIDEO = REPO.parent / "shared" / "data" / "human_hand_video.mp4"
LABELS = REPO / "dexhand" / "configs" / "retarget" / "human_hand_video_labels.yaml"
PASSES = 2
CLOSED_MM = 15.0
OPEN_MM = 30.0
# The One Euro setting recommended for teleoperation (min_cutoff Hz, beta 1/m); the low-pass
# is the paper's first-order filter with gain 0.5.
ONE_EURO = {"min_cutoff": 3.0, "beta": 30.0}


@contextmanager
def one_core():
    """Pin this process to one CPU (the last allowed one) for the duration."""
    if not hasattr(os, "sched_setaffinity"):
        yield None
        return
    allowed = os.sched_getaffinity(0)
    cpu = max(allowed)
    os.sched_setaffinity(0, {cpu})
    try:
        yield cpu
    finally:
        os.sched_setaffinity(0, allowed)


def calibration_ms() -> float:
    """CPU time of a fixed pure-Python loop: a yardstick for the machine's current speed."""
    t0 = time.thread_time()
    s = 0.0
    for i in range(100_000):
        s += math.sin(i * 1e-3) * 1.0001
    return round((time.thread_time() - t0) * 1e3, 2)


def real_keypoints() -> np.ndarray | None:
    if not KEYPOINTS.is_file() and VIDEO.is_file():
        cmd = [sys.executable, "-m", "dexhand", "track", "--video", str(VIDEO)]
        subprocess.run([*cmd, "--output", str(KEYPOINTS), "--quiet"], check=False, cwd=REPO)
    return np.load(KEYPOINTS).astype(float) if KEYPOINTS.is_file() else None


def run_sequence(kp: np.ndarray, cfg, hand: str = "right", filt=None, calibrate=True) -> dict:
    """Retarget a sequence with a fresh retargeter; per-frame solutions and statistics."""
    from dexhand.teleop.retarget.retargeter import Retargeter

    rt = Retargeter(cfg)
    if calibrate:
        rt.calibrate(kp)
    q, ms, cpu, evals = [], [], [], []
    for frame in kp:
        if filt is not None:
            frame = filt(frame)
        q.append(rt.retarget(frame, hand))
        ms.append(rt.info.ms)
        cpu.append(rt.info.cpu_ms)
        evals.append(rt.info.evaluations)
    return {"rt": rt, "q": np.array(q), "ms": np.array(ms), "cpu_ms": np.array(cpu),
            "evals": np.array(evals)}  # fmt: skip


def timed(kp: np.ndarray, cfg, hand: str = "right") -> dict:
    runs = [run_sequence(kp, cfg, hand) for _ in range(PASSES)]
    return min(runs, key=lambda r: float(np.median(r["cpu_ms"])))


def speed_stats(run: dict) -> dict:
    return {
        "ms_per_frame_median": round(float(np.median(run["ms"])), 4),
        "ms_per_frame_p95": round(float(np.percentile(run["ms"], 95)), 4),
        "cpu_ms_per_frame_median": round(float(np.median(run["cpu_ms"])), 4),
        "cpu_ms_per_frame_p95": round(float(np.percentile(run["cpu_ms"], 95)), 4),
        "evaluations_per_frame_mean": round(float(np.mean(run["evals"])), 2),
        "evaluations_per_frame_median": float(np.median(run["evals"])),
        "solver_failures": run["rt"].info.failures,
        "time_cap_hits": run["rt"].info.timeouts,
        **solve_counts(run["rt"]),
    }


def solve_counts(rt) -> dict:
    """How the group solves ended: skipped (warm start already a solution), stopped by the
    Gauss-Newton predicted-decrease test, seeded from the grid, repeated with all limits."""
    probs = rt._problems.values()
    return {
        f"solves_{k}": sum(getattr(p, k, 0) for p in probs)
        for k in ("skipped", "stopped", "seeded", "refits")
    }


def tip_error(kp: np.ndarray, run: dict, hand: str = "right") -> np.ndarray:
    from dexhand.teleop.palm_frame import to_palm
    from dexhand.teleop.retarget.metrics import fingertip_errors_mm

    rt = run["rt"]
    return fingertip_errors_mm(to_palm(kp, hand), run["q"], rt, rt.alpha())


def jitter(q: np.ndarray) -> dict:
    """Mean step and acceleration, and branch jumps: frames where some joint moves more than
    20 / 45 deg from the frame before (issue 23: a grasp must not jump between solutions)."""
    deg = np.degrees(q)
    step = np.nan_to_num(np.abs(np.diff(deg, axis=0)).max(axis=1))
    return {
        "mean_abs_step_deg": round(float(np.mean(np.abs(np.diff(deg, axis=0)))), 4),
        "mean_abs_accel_deg": round(float(np.mean(np.abs(np.diff(deg, 2, axis=0)))), 4),
        "jumps_over_20deg": int((step > 20).sum()),
        "jumps_over_45deg": int((step > 45).sum()),
        "largest_step_deg": round(float(step.max()), 1),
    }


def pinch_stats(run: dict, labels: dict) -> dict:
    from dexhand.teleop.retarget.metrics import thumb_gaps_mm

    gaps = thumb_gaps_mm(run["q"], run["rt"])
    out: dict = {}
    for finger, (a, b) in labels["pinches"].items():
        g = gaps[finger][a : b + 1]
        out[f"{finger}_frames"] = [a, b]
        out[f"{finger}_closed_fraction"] = round(float(np.mean(g < CLOSED_MM)), 3)
        out[f"{finger}_median_gap_mm"] = round(float(np.median(g)), 2)
    opened = [t for a, b in labels["open"] for t in range(a, b + 1)]
    out["open_frames"] = len(opened)
    out["open_min_gap_mm"] = round(float(min(gaps[f][opened].min() for f in gaps)), 2)
    fist = [t for a, b in labels.get("fist", []) for t in range(a, b + 1)]
    if fist:
        out["fist_min_gap_mm"] = round(float(min(gaps[f][fist].min() for f in gaps)), 2)
    return out


def real_benchmark(kp: np.ndarray, cfg) -> dict:
    from dexhand.teleop.filters import LowPassFilter, OneEuroFilter

    labels = yaml.safe_load(LABELS.read_text())
    run = timed(kp, cfg)
    err = tip_error(kp, run)
    pinch_frames = [t for a, b in labels["pinches"].values() for t in range(a, b + 1)]
    mask = np.ones(len(kp), bool)
    mask[pinch_frames] = False
    out = {"frames": len(kp), **speed_stats(run), "alpha": round(run["rt"].alpha(), 4)}
    out["fingertip_error_mm"] = round(float(err.mean()), 3)
    out["fingertip_error_mm_per_chain"] = dict(
        zip(run["rt"].names, np.round(err.mean(0), 2).tolist(), strict=True)
    )
    out["fingertip_error_mm_outside_pinches"] = round(float(err[mask].mean()), 3)
    # the pinch anchors move pinching tips to the robot's pinch places and the grasp-depth map
    # moves deeply curled fingers to the robot's curl, both on purpose: the error to the
    # human's own vectors without them, for comparison with other retargeters
    no_maps = {"pinch_anchors": None, "pinch_postures": None, "curl_follow_deg": None}
    plain = run_sequence(kp, dataclasses.replace(cfg, **no_maps))
    out["fingertip_error_mm_without_maps"] = round(float(tip_error(kp, plain).mean()), 3)
    out["jitter"] = jitter(run["q"])
    filters = (("one_euro", OneEuroFilter(**ONE_EURO)), ("lowpass", LowPassFilter(alpha=0.5)))
    for name, filt in filters:
        frun = run_sequence(kp, cfg, filt=filt)
        out[f"fingertip_error_mm_filtered_{name}"] = round(float(tip_error(kp, frun).mean()), 3)
        out[f"jitter_filtered_{name}"] = jitter(frun["q"])
        out[f"pinch_filtered_{name}"] = pinch_stats(frun, labels)
    out["pinch"] = pinch_stats(run, labels)
    return out


def synthetic_benchmark(cfg) -> dict:
    from dexhand.people.synthetic_hand import PINCH_FINGER, SyntheticHand
    from dexhand.teleop.retarget.metrics import thumb_gaps_mm

    out: dict = {}
    closed = {f: [] for f in PINCH_FINGER.values()}
    opened, ms, cpu, evals = [], [], [], []
    for seed in range(3):
        hand = SyntheticHand(seed=seed)
        seq = hand.sequence(cycles=2, motion=0.3, noise_m=0.001)
        run = timed(seq.keypoints, cfg)
        ms.append(run["ms"])
        cpu.append(run["cpu_ms"])
        evals.append(run["evals"])
        gaps = thumb_gaps_mm(run["q"], run["rt"])
        labels = np.array(seq.labels)
        for gesture, finger in PINCH_FINGER.items():
            held = np.where(labels == gesture)[0]
            closed[finger].extend((gaps[finger][held] < CLOSED_MM).tolist())
        held = np.where(labels == "open")[0]
        opened.append(min(gaps[f][held].min() for f in gaps))
    ms, cpu, evals = np.concatenate(ms), np.concatenate(cpu), np.concatenate(evals)
    out["frames"] = len(ms)
    out["ms_per_frame_median"] = round(float(np.median(ms)), 4)
    out["ms_per_frame_p95"] = round(float(np.percentile(ms, 95)), 4)
    out["cpu_ms_per_frame_median"] = round(float(np.median(cpu)), 4)
    out["evaluations_per_frame_mean"] = round(float(np.mean(evals)), 2)
    for finger, flags in closed.items():
        out[f"pinch_{finger}_closed_fraction"] = round(float(np.mean(flags)), 3)
    out["open_min_gap_mm"] = round(float(min(opened)), 2)
    return out


def run() -> dict:
    from dexhand.teleop.retarget.config import load_retarget_config

    cfg = load_retarget_config()
    result: dict = {"targets": {"ms_per_frame_median": 0.5, "fingertip_error_mm": 6.7,
                                "fingertip_error_mm_filtered": 10.0, "pinch_closed_fraction": 0.9,
                                "open_min_gap_mm": OPEN_MM}}  # fmt: skip
    with one_core() as cpu:
        result["cpu"] = cpu
        result["loadavg_before"] = [round(v, 2) for v in os.getloadavg()]
        result["calibration_ms_before"] = calibration_ms()
        kp = real_keypoints()
        if kp is None:
            result["real"] = {"skipped": f"no keypoints at {KEYPOINTS} and no video at {VIDEO}"}
        else:
            result["real"] = real_benchmark(kp, cfg)
        result["synthetic"] = synthetic_benchmark(cfg)
        result["calibration_ms_after"] = calibration_ms()
        result["loadavg_after"] = [round(v, 2) for v in os.getloadavg()]
    return result


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
