"""What the operator sees: ``dexhand teleop --display-save`` writes a rerun recording with the
camera frame and its landmarks, the pinches, the retargeting targets beside the robot's
fingertips, the robot and the stage timings, one entry per loop frame."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter

import numpy as np

ENTITIES = [
    "/camera/image", "/camera/landmarks", "/pinch/index", "/pinch/middle", "/pinch/ring",
    "/palm/targets", "/palm/robot_tips", "/palm/robot", "/timing/capture", "/timing/tracking",
    "/timing/filter", "/timing/retarget", "/timing/total",
]  # fmt: skip


def _rows(path) -> Counter:
    from rerun.experimental import RrdReader

    rows: Counter = Counter()
    for chunk in RrdReader(str(path)).store().stream().to_chunks():
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
    return rows


def test_a_short_video_run_saves_every_entity_once_per_frame(hand_video, tmp_path):
    rrd, stats = tmp_path / "view.rrd", tmp_path / "stats.json"
    cmd = [sys.executable, "-m", "dexhand", "teleop", "--robot", "dexhand_sim",
           "--source", f"video:{hand_video}", "--duration", "2", "--display-save", str(rrd),
           "--stats-json", str(stats)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    frames = json.loads(stats.read_text())["frames"]
    assert frames >= 10
    rows = _rows(rrd)
    assert {e: rows[e] for e in ENTITIES} == dict.fromkeys(ENTITIES, frames)


def test_the_view_logs_targets_and_reached_tips_in_the_palm_frame(hand_config):
    """In-process, on a synthetic source (no camera image): the targets are alpha times the
    human fingertips in the palm frame, the tips are the robot's FK of the action sent."""
    import rerun as rr

    from dexhand.teleop.gesture_teleop import DexHandGesture, DexHandGestureConfig
    from dexhand.teleop.operator_view import OperatorView

    teleop = DexHandGesture(DexHandGestureConfig(source="synthetic:2"))
    teleop.connect()
    logged: dict[str, object] = {}
    view = OperatorView.__new__(OperatorView)  # a recorder in place of a rerun stream
    view.rr, view.frame = rr, 0
    view.rec = type(
        "Rec",
        (),
        {
            "set_time": lambda *a, **k: None,
            "log": lambda self, name, value: logged.update({name: value}),
        },
    )()
    try:
        for _ in range(20):
            teleop.get_action()
        view.log(teleop, {"total": 1.0})
    finally:
        teleop.disconnect()
    assert "camera/image" not in logged  # a synthetic source has no camera frame
    tips = teleop.retargeter.robot_points(np.radians(teleop.output))
    got = np.asarray(logged["palm/robot_tips"].positions.as_arrow_array().to_pylist())
    want = np.array([tips[c][-1] for c in ("index", "middle", "ring", "thumb")])
    np.testing.assert_allclose(got, want, atol=1e-3)
    assert set(logged) >= {"pinch/index", "palm/targets", "palm/robot", "timing/total"}
