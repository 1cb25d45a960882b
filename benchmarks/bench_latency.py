"""Glass-to-servo latency: from a camera frame to the servo write it caused, per stage.

A webcam-like source: the shared video (``../shared/data/human_hand_video.mp4``, 1280x720)
paced at its 30 fps, MediaPipe in a background thread that keeps only the newest pose (as for
a live camera), the gesture teleoperator (filter, retargeting), then the robot's
``send_action`` at 30 Hz: the real-hand robot ``dexhand`` on the servo emulator (a
pseudo-terminal in another process, STS protocol) and the MuJoCo twin ``dexhand_sim``.

Per frame that reached the robot, with ``t0`` the moment the frame came out of the camera
(``HandPose.captured_at``): ``tracking`` (MediaPipe), ``queue`` (tracked until the
teleoperator's read returns the pose: the control loop's phase), ``filter``, ``retarget``,
``teleop_other`` (the rest of ``get_action``), ``safety`` (``send_action`` up to the write:
clamps, step limits, ticks), ``write`` (the sync write of the 16 goals leaving for the bus;
on the twin, setting the actuator targets), and ``total`` (``t0`` to the end of the write).
p50 / p95 / max in ms. The first
``WARMUP`` frames are left out (MediaPipe's first detection). A live camera adds its own
exposure and transfer before ``t0`` (not measurable here).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_bus import _Emulator, _robot

VIDEO = Path(__file__).resolve().parents[2] / "shared" / "data" / "human_hand_video.mp4"
FPS = 30
FRAMES = 240  # about 8 s at 30 fps
WARMUP = 15
STAGES = ("tracking", "queue", "filter", "retarget", "teleop_other", "safety", "write", "total")


def _teleop():
    import dexhand.people  # noqa: F401  (sources registered as the plugin does)
    from dexhand.teleop.gesture_teleop import DexHandGesture, DexHandGestureConfig

    cfg = DexHandGestureConfig(source=f"video:{VIDEO}", realtime=True, threaded=True)
    return DexHandGesture(cfg)


def _instrument(owner: object, name: str) -> dict[str, float]:
    """Wrap ``owner.name`` (the robot's write, the source's read) so that each call stamps
    its ``start`` and ``end``."""
    original = getattr(owner, name)
    stamps: dict[str, float] = {}

    def stamped(*args, **kwargs):
        stamps["start"] = time.perf_counter()
        out = original(*args, **kwargs)
        stamps["end"] = time.perf_counter()
        return out

    setattr(owner, name, stamped)
    return stamps


def measure(robot, write_attr: tuple[object, str], frames: int = FRAMES) -> dict:
    """Run the loop on a connected ``robot``; per-stage p50 / p95 / max (ms)."""
    teleop = _teleop()
    teleop.connect()
    stamps = _instrument(*write_attr)
    taken = _instrument(teleop.source, "read")  # when the loop got the pose
    rows: list[dict[str, float]] = []
    seen: set[int] = set()
    period = 1.0 / FPS
    try:
        next_tick = time.perf_counter()
        while len(rows) < frames + WARMUP:
            action = teleop.get_action()
            got = time.perf_counter()
            robot.send_action(action)
            pose = teleop.last_pose
            if pose is not None and pose.captured_at is not None and id(pose) not in seen:
                seen.add(id(pose))
                t = teleop.last_timings
                tracked = pose.captured_at + t.get("tracking", 0.0) / 1e3
                teleop_ms = 1e3 * (got - taken["end"])
                rows.append({
                    "tracking": t.get("tracking", 0.0),
                    "queue": 1e3 * (taken["end"] - tracked),
                    "filter": t.get("filter", 0.0),
                    "retarget": t.get("retarget", 0.0),
                    "teleop_other": teleop_ms - t.get("filter", 0.0) - t.get("retarget", 0.0),
                    "safety": 1e3 * (stamps["start"] - got),
                    "write": 1e3 * (stamps["end"] - stamps["start"]),
                    "total": 1e3 * (stamps["end"] - pose.captured_at),
                })  # fmt: skip
            next_tick += period
            time.sleep(max(0.0, next_tick - time.perf_counter()))
    finally:
        teleop.disconnect()
    kept = rows[WARMUP:]
    out: dict = {"frames": len(kept)}
    for stage in STAGES:
        v = np.array([r[stage] for r in kept])
        out[stage] = {"p50_ms": round(float(np.median(v)), 2),
                      "p95_ms": round(float(np.percentile(v, 95)), 2),
                      "max_ms": round(float(v.max()), 2)}  # fmt: skip
    return out


def on_emulator() -> dict:
    with _Emulator("feetech-sts") as (port, cal_dir, robot_id):
        robot = _robot(port, cal_dir, robot_id, "feetech-sts")
        robot.connect(calibrate=False)
        try:
            return measure(robot, (robot, "_write_goal_ticks"))
        finally:
            robot.disconnect()


def on_sim() -> dict:
    from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig

    robot = DexHandSim(DexHandSimConfig())
    robot.connect()
    try:
        return measure(robot, (robot.sim, "set_target"))
    finally:
        robot.disconnect()


def run() -> dict:
    if not VIDEO.is_file():
        return {"skipped": f"no video at {VIDEO}"}
    result = {"fps": FPS, "source": "shared video, paced 30 fps, MediaPipe complexity 1",
              "emulator_sts": on_emulator(), "sim": on_sim()}  # fmt: skip
    for name in ("emulator_sts", "sim"):
        r = result[name]
        print(f"{name}: " + ", ".join(f"{s} {r[s]['p50_ms']}/{r[s]['p95_ms']}" for s in STAGES),
              file=sys.stderr)  # fmt: skip
    return result


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
