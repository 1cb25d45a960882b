"""Tracking benchmarks: MediaPipe ms/frame, filter lag and jitter, and the live loop rate.

- ``mediapipe``: ``dexhand track``'s tracking time per frame of the shared video (1280x720)
  for model complexity 1 (all frames) and 0 (the first 300), and the detection rate.
- ``filters``: for each preset, the step delay (50 %, frames and ms) and cross-correlation lag
  on a hand-like test signal, the jitter left on a still hand (``noise_ratio``), and on the
  real keypoints (palm frame) the lag behind the unfiltered keypoints, the frame-to-frame
  jitter (std of the second difference) relative to unfiltered, and the mean change of the
  fingertip-to-wrist vectors the filter causes (human mm; the lag's share of the retargeting
  error after filtering).
- ``loop``: LeRobot's ``teleop_loop`` (what ``lerobot-teleoperate`` runs) with the
  ``dexhand_gesture`` teleoperator on the video (MediaPipe included) and ``dexhand_sim``,
  uncapped: frames per second and per-stage latency, for MediaPipe model complexity 1 (the
  default) and 0, and with MediaPipe in the loop's thread instead of its own
  (``threaded=False``); the same with the synthetic source. Target: >= 30 frames/s from the video
  on 2 cores. The 1-minute load average is recorded: on a shared machine it explains slow runs.
"""

from __future__ import annotations

import contextlib
import io
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

VIDEO = Path(__file__).resolve().parents[2] / "shared" / "data" / "human_hand_video.mp4"
FILTERS = (
    "lowpass:alpha=0.5",
    "lowpass:alpha=0.6",
    "lowpass:cutoff_hz=6",
    "one_euro:min_cutoff=1,beta=10",
    "one_euro:min_cutoff=2,beta=40",  # the teleoperator's default
)
TIPS = [4, 8, 12, 16]  # thumb, index, middle, ring tips


def _pct(values: list[float] | np.ndarray) -> dict[str, float]:
    arr = np.asarray(values, dtype=float)
    return {
        "median_ms": round(float(np.median(arr)), 3),
        "p95_ms": round(float(np.percentile(arr, 95)), 3),
        "mean_ms": round(float(arr.mean()), 3),
    }


def bench_mediapipe(video: Path) -> tuple[dict[str, Any], np.ndarray]:
    from dexhand.teleop.tracking import track_video

    out: dict[str, Any] = {}
    kp = np.empty((0, 21, 3))
    for complexity, frames in ((1, None), (0, 300)):
        start = time.perf_counter()
        kps, meta = track_video(video, model_complexity=complexity, max_frames=frames,
                                progress=False)  # fmt: skip
        wall = time.perf_counter() - start
        out[f"complexity_{complexity}"] = {
            "frames": meta["frames"],
            "detection_rate": round(meta["detection_rate"], 4),
            **_pct(meta["ms_per_frame"]),
            "decode_median_ms": round(float(np.median(meta["capture_ms"])), 3),
            "wall_fps": round(meta["frames"] / wall, 1),
        }
        if complexity == 1:
            kp = kps.astype(float)
    return out, kp


def _second_diff_std(x: np.ndarray) -> float:
    ok = np.isfinite(x).all(axis=(1, 2))
    return float(np.std(np.diff(x[ok], n=2, axis=0)))


def bench_filters(real_kp: np.ndarray | None) -> dict[str, Any]:
    from dexhand.teleop.filters import filter_signal, make_filter, measure_lag, xcorr_lag
    from dexhand.teleop.palm_frame import to_palm

    palm = to_palm(real_kp) if real_kp is not None and len(real_kp) else None
    out: dict[str, Any] = {}
    for spec in FILTERS:
        lag = measure_lag(make_filter(spec))
        row = {
            "step_delay50_ms": round(lag["delay50_ms"], 2),
            "step_delay90_frames": round(lag["delay90_frames"], 2),
            "test_signal_lag_ms": round(lag["xcorr_lag_ms"], 2),
            "still_hand_noise_ratio": round(lag["noise_ratio"], 3),
        }
        if palm is not None:
            start = time.perf_counter()
            filtered = filter_signal(make_filter(spec), palm, 30.0)
            per_frame = 1000 * (time.perf_counter() - start) / len(palm)
            row["real_lag_ms"] = round(1000 * xcorr_lag(palm, filtered) / 30.0, 2)
            row["real_jitter_ratio"] = round(_second_diff_std(filtered) / _second_diff_std(palm), 3)
            # what the filter's lag costs: fingertip-to-wrist vectors, filtered vs raw (human mm)
            err = filtered[:, TIPS] - filtered[:, :1] - (palm[:, TIPS] - palm[:, :1])
            row["real_tip_vector_err_mm"] = round(
                1000 * float(np.nanmean(np.linalg.norm(err, axis=-1))), 2
            )
            row["ms_per_frame"] = round(per_frame, 4)
        out[spec] = row
    return out


def bench_loop(source: str, frames: int | None = None, **teleop_options: Any) -> dict[str, Any]:
    """LeRobot's teleop_loop, uncapped, until the source ends (or ``frames`` have run)."""
    from lerobot.processor import make_default_processors
    from lerobot.robots import make_robot_from_config
    from lerobot.scripts.lerobot_teleoperate import teleop_loop

    import dexhand.lerobot_ext.registrations as registrations
    from dexhand.robots.sim.sim_robot import DexHandSimConfig
    from dexhand.teleop.gesture_teleop import DexHandGesture, DexHandGestureConfig, SourceEnded

    registrations.register_all()
    cfg = DexHandGestureConfig(id="bench", source=source, stop_at_end=True, **teleop_options)
    teleop = DexHandGesture(cfg)
    robot = make_robot_from_config(DexHandSimConfig())
    teleop.connect()
    robot.connect()
    fps_cap = 10_000
    duration = None if frames is None else frames / 200.0  # synthetic runs ~200 Hz or less
    start = time.perf_counter()
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # teleop_loop prints every frame
            teleop_loop(teleop, robot, fps_cap, *make_default_processors(), duration=duration)
    except SourceEnded:
        pass
    finally:
        wall = time.perf_counter() - start
        stats = teleop.latency_stats()
        teleop.disconnect()
        robot.disconnect()
    out: dict[str, Any] = {
        "frames": stats["frames"],
        "loop_fps": round(stats["frames"] / wall, 1),
        "detection_rate": round(stats["detection_rate"], 4),
    }
    for stage in ("capture", "tracking", "filter", "retarget", "total"):
        if stage in stats:
            out[f"{stage}_p50_ms"] = round(stats[stage]["p50_ms"], 3)
            out[f"{stage}_p95_ms"] = round(stats[stage]["p95_ms"], 3)
    return out


def run() -> dict[str, Any]:
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")
    # other processes on a 2-core machine slow MediaPipe directly: record the load
    result: dict[str, Any] = {"cpu_count": os.cpu_count(), "load_avg_1min_start": _load()}
    real = None
    if VIDEO.is_file():
        result["mediapipe"], real = bench_mediapipe(VIDEO)
    else:
        result["mediapipe"] = {"skipped": f"video not found: {VIDEO}"}
    result["filters"] = bench_filters(real)
    if VIDEO.is_file():
        result["loop_video"] = bench_loop(f"video:{VIDEO}")
        result["loop_video"]["target_fps"] = 30.0
        result["loop_video_complexity_0"] = bench_loop(f"video:{VIDEO}", model_complexity=0)
        result["loop_video_unthreaded"] = bench_loop(f"video:{VIDEO}", threaded=False)
    result["loop_synthetic"] = bench_loop("synthetic", frames=600)
    result["load_avg_1min_end"] = _load()
    return result


def _load() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
