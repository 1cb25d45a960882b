"""The ``dexhand_gesture`` teleoperator: keys, limits, no NaN, lost tracking, invariances,
latency statistics, and the native ``lerobot-teleoperate`` / ``dexhand teleop`` loops."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from lerobot.teleoperators import make_teleoperator_from_config
from scipy.spatial.transform import Rotation

from dexhand.people.synthetic_hand import SyntheticHand
from dexhand.tasks import PINCH_THRESHOLD_M
from dexhand.teleop.gesture_teleop import DexHandGesture, DexHandGestureConfig, SourceEnded

FPS = 30.0

# A robot pinch: the pinch task's success gap (its pads-facing pinch holds its tips 9-17 mm
# apart: teleop/retarget/postures.py).
PINCH_MM = 1000.0 * PINCH_THRESHOLD_M


def _teleop(**kw) -> DexHandGesture:
    kw.setdefault("id", "test")
    # no solver time cap: results must not depend on how busy the machine is
    kw.setdefault("retarget_options", {"max_time_ms": 1e4})
    teleop = make_teleoperator_from_config(DexHandGestureConfig(**kw))
    assert isinstance(teleop, DexHandGesture)
    return teleop


def _actions(teleop: DexHandGesture, n: int) -> np.ndarray:
    return np.array([list(teleop.get_action().values()) for _ in range(n)])


def _save(tmp_path: Path, kp: np.ndarray, name: str = "kp.npy") -> Path:
    path = tmp_path / name
    np.save(path, kp)
    (tmp_path / f"{name}.json").write_text(json.dumps({"fps": FPS}))
    return path


@pytest.fixture(scope="module")
def fist_clip() -> np.ndarray:
    """A hand holding a fist in a random camera pose, 45 frames."""
    seq = SyntheticHand(seed=5).sequence(["fist"], fps=FPS, hold_s=1.5, camera="random")
    return seq.keypoints


def test_actions_are_the_robots_keys_in_limits_and_finite(hand_config):
    from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig

    teleop = _teleop(source="synthetic:1", dropout=0.2)
    expected = [f"{n}.pos" for n in hand_config.joint_names]
    assert list(teleop.action_features) == expected
    assert list(teleop.action_features) == list(DexHandSim(DexHandSimConfig()).action_features)
    teleop.connect()
    actions = [teleop.get_action() for _ in range(120)]
    teleop.disconnect()
    assert all(list(a) == expected for a in actions)
    q = np.array([list(a.values()) for a in actions])
    assert np.isfinite(q).all()
    lo, hi = np.degrees(hand_config.lower), np.degrees(hand_config.upper)
    assert (q >= lo - 1e-9).all() and (q <= hi + 1e-9).all()
    assert np.ptp(q, axis=0).max() > 30.0  # the gestures move the hand
    stats = teleop.latency_stats()
    assert stats["frames"] == 120 and 0.65 < stats["detection_rate"] < 0.95
    for stage in ("tracking", "filter", "retarget", "total"):
        assert stats[stage]["p50_ms"] >= 0 and stats[stage]["n"] > 0
    assert stats["total"]["p95_ms"] >= stats["retarget"]["p50_ms"]


def test_lost_tracking_holds_then_eases_to_rest(tmp_path, fist_clip):
    kp = np.concatenate([fist_clip[:30], np.full((45, 21, 3), np.nan), fist_clip[30:45]])
    rest = [5.0] * 16
    teleop = _teleop(source=f"keypoints:{_save(tmp_path, kp)}", filter="none", hold_s=0.5,
                     ease_s=0.5, reacquire_s=0.2, rest_pose=rest)  # fmt: skip
    teleop.connect()
    states, q = [], []
    for _ in range(len(kp)):
        q.append(list(teleop.get_action().values()))
        states.append(teleop.state)
    q = np.array(q)
    tracked = q[29]
    rest = np.clip(rest, np.degrees(teleop.hand_config.lower), np.degrees(teleop.hand_config.upper))
    assert np.abs(tracked - rest).max() > 30.0  # a fist is far from the rest pose
    assert states[:30] == ["tracking"] * 30
    # frames 30..44: up to hold_s = 0.5 s (15 frames) after the last detection: held exactly
    np.testing.assert_array_equal(q[30:45], np.repeat(tracked[None], 15, 0))
    assert set(states[30:45]) == {"holding"}
    # then a smooth, monotone approach that reaches rest ease_s = 0.5 s (15 frames) later:
    # frame 59 is 30 frames (1 s = hold_s + ease_s) after the last detection (frame 29)
    dist = np.abs(q[44:60] - rest).max(1)
    assert (np.diff(dist) < 0).all() and dist[-1] == pytest.approx(0.0, abs=1e-9)
    assert np.abs(np.diff(q[44:60], axis=0)).max() < 0.2 * np.abs(tracked - rest).max()
    np.testing.assert_allclose(q[59:75], np.repeat(rest[None], 16, 0))
    assert states[74] == "rest"
    # found again: blends back over reacquire_s (6 frames) instead of jumping
    assert states[75:81] == ["reacquiring"] * 6 and states[-1] == "tracking"
    assert np.abs(q[75] - rest).max() < 0.2 * np.abs(tracked - rest).max()
    np.testing.assert_allclose(q[-1], tracked, atol=0.5)
    # at the end of a finite source: lost tracking (hold, then rest), or SourceEnded
    end = _actions(teleop, 40)
    np.testing.assert_array_equal(end[:10], np.repeat(q[-1][None], 10, 0))
    np.testing.assert_allclose(end[-1], rest)
    teleop.disconnect()
    stopping = _teleop(source=f"keypoints:{_save(tmp_path, kp)}", stop_at_end=True)
    stopping.connect()
    _actions(stopping, len(kp))
    with pytest.raises(SourceEnded, match="has no more frames"):
        stopping.get_action()


def test_invariant_to_camera_pose_and_handedness(tmp_path, fist_clip):
    rot = Rotation.from_euler("xyz", [40, -70, 120], degrees=True).as_matrix()
    moved = fist_clip @ rot.T + np.array([0.3, -0.2, 0.9])
    mirrored = fist_clip * np.array([-1.0, 1.0, 1.0])  # the same gesture by a left hand
    runs = {}
    for name, kp, hand in (("ref", fist_clip, "right"), ("moved", moved, "right"),
                           ("left", mirrored, "left")):  # fmt: skip
        teleop = _teleop(source=f"keypoints:{_save(tmp_path, kp, name + '.npy')}", hand=hand)
        teleop.connect()
        runs[name] = _actions(teleop, len(kp))
        teleop.disconnect()
    # identical up to the solver tolerance (the inputs differ by float rounding only)
    np.testing.assert_allclose(runs["moved"], runs["ref"], atol=1e-3)
    np.testing.assert_allclose(runs["left"], runs["ref"], atol=1e-3)
    wrong = _teleop(source=f"keypoints:{tmp_path / 'left.npy'}", hand="right")
    wrong.connect()
    assert np.abs(_actions(wrong, len(fist_clip)) - runs["ref"]).max() > 10.0
    wrong.disconnect()


def test_bad_config_is_named():
    with pytest.raises(ValueError, match="teleop.hand must be 'right' or 'left'"):
        DexHandGestureConfig(hand="both")
    with pytest.raises(ValueError, match="teleop.rest_pose must be 16 finite angles"):
        DexHandGesture(DexHandGestureConfig(rest_pose=[0.0, 1.0]))
    with pytest.raises(ValueError, match="teleop.model_complexity must be 0 or 1"):
        DexHandGestureConfig(model_complexity=2)
    with pytest.raises(ValueError, match="unknown filter"):
        DexHandGesture(DexHandGestureConfig(filter="kalman"))
    with pytest.raises(ValueError, match="unknown hand-pose source 'kinect'"):
        DexHandGesture(DexHandGestureConfig(source="kinect")).connect()


def test_dexhand_teleop_command_runs_the_lerobot_loop(tmp_path, fist_clip, capsys):
    from dexhand.lerobot_ext.cli import main

    src = _save(tmp_path, fist_clip)
    stats_path = tmp_path / "stats.json"
    rc = main(["teleop", "--source", f"keypoints:{src}", "--robot", "dexhand_sim", "--fps", "200",
               "--stats-json", str(stats_path)])  # fmt: skip
    assert rc == 0
    stats = json.loads(stats_path.read_text())
    assert stats["frames"] == len(fist_clip) and stats["stop"] == "end of source"
    assert stats["detection_rate"] == 1.0 and stats["loop_hz"] > 0
    assert "frames in" in capsys.readouterr().out
    assert main(["teleop", "--robot", "toaster"]) == 2  # a user error: one line, exit 2
    assert "dexhand teleop: error: unknown robot 'toaster'" in capsys.readouterr().err


def test_native_lerobot_teleoperate():
    env = dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL="egl")
    exe = Path(sys.executable).with_name("lerobot-teleoperate")
    cmd = [str(exe), "--robot.type=dexhand_sim", "--teleop.type=dexhand_gesture",
           "--teleop.source=synthetic", "--teleop_time_s=1.5", "--fps=30"]  # fmt: skip
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Teleop loop time" in proc.stdout


def test_synthetic_pinches_close_through_the_whole_pipeline():
    from dexhand.teleop.retarget.metrics import thumb_gaps_mm

    opts = {"hold_s": 0.5, "transition_s": 0.3}
    teleop = _teleop(source="synthetic:3", source_options=opts)  # default filter included
    teleop.connect()
    q, labels = [], []
    for _ in range(4 * 5 * 24):  # four shuffled cycles of the five gestures
        q.append(list(teleop.get_action().values()))
        labels.append(teleop.source.label)
    teleop.disconnect()
    gaps = thumb_gaps_mm(np.radians(np.array(q)), teleop.retargeter)
    labels = np.array(labels)
    # the filter needs a few frames to arrive: judge each hold after its first 5 frames
    settled = np.array([i >= 5 and (labels[i - 5 : i + 1] == labels[i]).all()
                        for i in range(len(labels))])  # fmt: skip
    for finger in ("index", "middle", "ring"):
        pinch = settled & (labels == f"pinch_{finger}")
        assert pinch.sum() >= 30
        assert (gaps[finger][pinch] < PINCH_MM).mean() >= 0.9, finger
    open_hand = settled & (labels == "open")
    assert open_hand.sum() >= 30
    assert min(gaps[f][open_hand].min() for f in ("index", "middle", "ring")) > 30.0
