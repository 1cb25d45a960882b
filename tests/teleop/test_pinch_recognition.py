"""Pinch recognition from the whole hand: real pinches close, thumbs resting on folded fingers,
loose O's, fists and open hands do not; graded and stateless; thresholds from the config."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from dexhand.people.synthetic_hand import GESTURES, HANDSHAPES, PINCH_LABEL, SyntheticHand
from dexhand.people.synthetic_handshapes import tracked_keypoints
from dexhand.teleop.keypoints import DIGIT_KEYPOINTS, thumb_tip_distances
from dexhand.teleop.pinch import (
    PINCH_FINGERS,
    SHAPE_FEATURES,
    PinchThresholds,
    behind,
    explain,
    extension,
    hand_size,
    pinch_activations,
    pinch_gates,
    reach,
)
from dexhand.teleop.retarget.config import RetargetConfig, load_retarget_config
from dexhand.teleop.retarget.metrics import thumb_gaps_mm
from dexhand.teleop.retarget.retargeter import Retargeter

CONFIGS = Path(__file__).resolve().parents[2] / "dexhand" / "configs" / "retarget"
LABELS = CONFIGS / "human_hand_video_labels.yaml"
# The pinch a person calls each handshape, written out here (not read from the hand).
EXPECTED = {
    "open": "none", "fist": "none", "pinch_index": "index", "pinch_middle": "middle",
    "pinch_ring": "ring", "count_one": "none", "count_two": "none", "fist_thumb_over": "none",
    "loose_o": "none", "near_miss_index": "index", "near_miss_middle": "middle",
    "near_miss_ring": "ring", "pinch_index_curled": "index", "pinch_middle_curled": "middle",
    "pinch_ring_curled": "ring",
}  # fmt: skip
CLOSED_MM = 20.0  # a robot pinch: the pinch task's success gap (its pads-facing pinch: 9-17 mm)
SEEDS = range(100, 112)  # not the seeds the thresholds were looked at with (0-39)
NOISE_M = 0.002


def _config() -> RetargetConfig:
    cfg = load_retarget_config()
    cfg.max_time_ms = 1e4  # a loaded test machine must not cut solves short
    return cfg


def _robot_pinch(q: np.ndarray, rt: Retargeter) -> list[str]:
    gaps = thumb_gaps_mm(np.atleast_2d(q), rt)
    g = np.stack([gaps[f] for f in PINCH_FINGERS], axis=-1)
    best = np.argmin(g, axis=-1)
    return [PINCH_FINGERS[b] if g[t, b] < CLOSED_MM else "none" for t, b in enumerate(best)]


@pytest.fixture(scope="module")
def hands():
    return [SyntheticHand(seed=s) for s in SEEDS]


def test_labels_name_every_handshape():
    assert set(GESTURES + HANDSHAPES) == set(EXPECTED) == set(PINCH_LABEL)
    assert {g: PINCH_LABEL[g] or "none" for g in EXPECTED} == EXPECTED


def test_each_synthetic_handshape_gets_the_right_robot_pinch(hands, hand_config):
    """From an open hand into the handshape and held (2 mm keypoint noise, fresh each frame):
    the robot's pinch over the last 5 of 8 frames is the person's in >= 95 % of them."""
    rt = Retargeter(_config(), hand_config)
    right: dict[str, list[bool]] = {g: [] for g in EXPECTED}
    for hand in hands:
        rng = np.random.default_rng(hand.seed)
        open_kp = hand.keypoints("open")
        for g, want in EXPECTED.items():
            kp = hand.keypoints(g)
            rt.reset()
            rt.calibrate(open_kp[None])
            for _ in range(2):
                rt.retarget(open_kp + rng.normal(0, NOISE_M, (21, 3)))
            q = [rt.retarget(kp + rng.normal(0, NOISE_M, (21, 3))) for _ in range(8)]
            right[g] += [p == want for p in _robot_pinch(np.array(q[-5:]), rt)]
    shares = {g: float(np.mean(v)) for g, v in right.items()}
    assert {g: s for g, s in shares.items() if s < 0.95} == {}


def test_handshapes_have_the_geometry_they_are_named_for(hands):
    for hand in hands:
        for f in PINCH_FINGERS:
            d = thumb_tip_distances(hand.keypoints(f"near_miss_{f}"))[f]
            assert 0.0045 < d < 0.0165, (hand.seed, f, d)  # tips 5-15 mm apart (+- 1 mm solve)
            assert thumb_tip_distances(hand.keypoints(f"pinch_{f}_curled"))[f] < 0.008
        for g, up in (("count_one", ("index",)), ("count_two", ("index", "middle"))):
            kp = hand.keypoints(g)
            assert all(extension(kp, f) > 0.9 for f in up), (hand.seed, g)
            folded = [f for f in ("middle", "ring", "pinky") if f not in up]
            assert all(extension(kp, f) < 0.6 for f in folded), (hand.seed, g)
            # the thumb tip rests on a folded finger's middle phalanx (joint centres: the two
            # surfaces are 12-16 mm out, so within 20 mm of the PIP-DIP line)
            assert min(_to_segment(kp, f) for f in folded) < 0.020, (hand.seed, g)
        o = thumb_tip_distances(hand.keypoints("loose_o"))
        assert 0.015 < min(o["index"], o["middle"]) and abs(o["index"] / o["middle"] - 1) < 0.15


def _to_segment(kp: np.ndarray, finger: str) -> float:
    """Distance (m) from the thumb tip to a finger's PIP-DIP segment."""
    _, pip, dip, _ = DIGIT_KEYPOINTS[finger]
    a, b, p = kp[pip], kp[dip], kp[4]
    t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return float(np.linalg.norm(p - a - t * (b - a)))


def test_handshapes_leave_the_gestures_and_sequences_unchanged():
    a, b = SyntheticHand(seed=5), SyntheticHand(seed=5)
    for g in HANDSHAPES:
        a.keypoints(g)
    np.testing.assert_array_equal(a.sequence(cycles=1).keypoints, b.sequence(cycles=1).keypoints)
    np.testing.assert_array_equal(
        a.keypoints("count_one"), SyntheticHand(seed=5).keypoints("count_one")
    )


def test_the_shape_score_is_what_stops_a_thumb_on_folded_fingers(hands):
    """Explainable: on counting and thumb-over fists the finger nearest the thumb is curled
    into the palm with the other tips close by (shape gate 0 in >= 95 %), while every pinch
    passes that gate (> 0.5; fully, > 0.9, in >= 90 %: pinch_middle_curled, the others tucked,
    is the weakest, 0.57 at worst, which the real photos' pinches never show); ``explain``
    names each input's share of the logit."""
    th = PinchThresholds()
    model = th.model()
    stopped, passed = [], []
    for hand in hands:
        for g in ("count_one", "count_two", "fist_thumb_over"):
            kp = hand.keypoints(g)
            d = thumb_tip_distances(kp)
            f = min(PINCH_FINGERS, key=d.get)
            stopped.append(pinch_gates(kp, f, th)["shape"] == 0.0)
        for f in PINCH_FINGERS:
            for g in (f"pinch_{f}", f"pinch_{f}_curled", f"near_miss_{f}"):
                why = explain(hand.keypoints(g), f, th)
                assert why["shape"] > 0.5, (hand.seed, g)
                passed.append(why["shape"] > 0.9)
    assert np.mean(stopped) >= 0.95 and np.mean(passed) >= 0.9
    # a share is what the logit loses with that input at its training mean
    why = explain(hands[0].keypoints("count_two"), "ring", th)
    top = max(model.inputs, key=lambda n: abs(why[f"{n}_share"]))
    x = np.array([why[n] for n in model.inputs])
    x[model.inputs.index(top)] = model.mean[model.inputs.index(top)]
    assert why["shape_logit"] - model.logit(x) == pytest.approx(why[f"{top}_share"], abs=1e-9)
    assert set(SHAPE_FEATURES) <= set(model.inputs)


def test_a_bad_shape_model_file_is_named(tmp_path):
    from dexhand.teleop.pinch_model import load_shape_model

    good = json.loads((CONFIGS / "pinch_shape_model.json").read_text())
    for name, data in (("missing.json", None), ("short.json", {**good, "w2": good["w2"][:-1]}),
                       ("nan.json", {**good, "b2": float("nan")})):  # fmt: skip
        path = tmp_path / name
        if data is not None:
            path.write_text(json.dumps(data))
        with pytest.raises(ValueError, match=rf"pinch shape model .*{name}"):
            load_shape_model(str(path))
    with pytest.raises(ValueError, match="missing.json"):
        missing = {"shape_model": str(tmp_path / "missing.json")}
        RetargetConfig.from_dict({"pinch_thresholds": missing})


def test_tracked_folds_that_pass_the_distance_gate_are_stopped_by_the_shape(hands):
    """A tracker reads folded fingers less folded (tracked_keypoints): resting poses then pass
    the distance gate. The shape score stops most of them, and a 0 gate is a 0 activation."""
    th = PinchThresholds()
    passed, stopped = 0, 0
    for hand in hands:
        rng = np.random.default_rng(hand.seed)
        for g in ("count_one", "count_two", "fist_thumb_over", "fist"):
            for _ in range(5):
                kp = tracked_keypoints(hand, g, rng)
                d = thumb_tip_distances(kp)
                f = min(PINCH_FINGERS, key=d.get)
                gates = pinch_gates(kp, f, th)
                if gates["distance"] > 0.5:
                    passed += 1
                    act = pinch_activations(kp, th)[f]
                    stopped += act < 0.5
                    if gates["shape"] == 0.0:
                        assert act == 0.0, (hand.seed, g)
    assert passed >= 20 and stopped >= 0.75 * passed, (passed, stopped)


def test_tracker_like_counting_poses_rarely_pinch_and_curled_pinches_still_do(hands):
    """Issue 13's handshape, as a synthetic tracker reports it (tracked_keypoints, 2 mm noise):
    the thumb resting on a curled finger makes no pinch (top activation below 0.5) in >= 80 %
    of frames, while the pinches that look most like it (the other fingers folded, or the tips
    5-15 mm apart) keep >= 70 %. Measured with the shape model fitted on real hands (issue 26):
    count_two 83 %, pinch_middle_curled 74 %, count_one 95 %, the others >= 98 %; with the
    linear score before it 93 / 91 %, at 95 % of real ring pinches instead of 98 %. The real
    photos decide (test_pinch_real_hands.py): the synthetic tracker's idea of a resting thumb
    is not a real person's. Through the retargeter the robot keeps >= 95 % on every drawn
    handshape (test_each_synthetic_handshape_gets_the_right_robot_pinch)."""
    th = PinchThresholds()
    right: dict[str, list[bool]] = {}
    for hand in hands:
        rng = np.random.default_rng([hand.seed, 13])
        size = hand_size(hand.keypoints("open"))  # the retargeter's calibrated size
        for g in ("count_one", "count_two", *(f"pinch_{f}_curled" for f in PINCH_FINGERS),
                  *(f"near_miss_{f}" for f in PINCH_FINGERS)):  # fmt: skip
            for _ in range(10):
                act = pinch_activations(tracked_keypoints(hand, g, rng), th, size)
                top = max(act, key=act.get)
                right.setdefault(g, []).append((top if act[top] >= 0.5 else "none") == EXPECTED[g])
    shares = {g: float(np.mean(v)) for g, v in right.items()}
    assert {g: s for g, s in shares.items() if s < (0.8 if g.startswith("count") else 0.7)} == {}


def test_behind_is_measured_along_the_wrist_to_middle_knuckle_axis():
    """A hand laid out by hand: the axis is +z (wrist at 0, middle MCP 0.1 m up), the thumb
    tip at z = 0.12 and the ring tip at z = 0.09 but far to the side: 0.03 m behind along the
    axis, 0.15 over a 0.2 m hand, whatever the sideways offsets (the wrist distances differ by
    less) and wherever the hand is turned."""
    kp = np.zeros((21, 3))
    kp[9] = [0.0, 0.0, 0.1]  # middle MCP
    kp[4] = [0.03, 0.02, 0.12]  # thumb tip
    kp[16] = [0.05, -0.06, 0.09]  # ring tip, off to the side
    assert behind(kp, "ring", size=0.2) == pytest.approx(0.15, abs=1e-12)
    rot = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    moved = kp @ rot.T + [0.3, -0.1, 0.5]
    assert behind(moved, "ring", size=0.2) == pytest.approx(0.15, abs=1e-12)
    assert behind(moved.tolist(), "ring", size=0.2) == pytest.approx(0.15, abs=1e-12)


def test_every_feature_is_scale_free(hands):
    for hand in hands[:4]:
        for g in ("count_one", "pinch_ring", "loose_o"):
            kp = hand.keypoints(g)
            for f in PINCH_FINGERS:
                assert behind(1.6 * kp, f) == pytest.approx(behind(kp, f), abs=1e-12)
                assert extension(0.6 * kp, f) == pytest.approx(extension(kp, f), abs=1e-12)
                assert reach(0.6 * kp, f) == pytest.approx(reach(kp, f), abs=1e-12)


def test_activation_is_the_product_of_the_gates_and_scale_free(hands):
    th = PinchThresholds()
    for hand in hands[:4]:
        for g in EXPECTED:
            kp = hand.keypoints(g)
            act = pinch_activations(kp, th)
            for f in PINCH_FINGERS:
                assert act[f] == pytest.approx(np.prod(list(pinch_gates(kp, f, th).values())))
            big = pinch_activations(1.3 * kp + 0.2, th)  # a bigger hand elsewhere: same pinch
            assert big == pytest.approx(act, abs=1e-9)


def test_release_opens_without_lag_or_hysteresis(hand_config):
    """Stateless and graded: through pinch -> open the activation only falls, is 0 from the
    first frame the geometry says open, and a frame reads the same whatever came before."""
    hand = SyntheticHand(seed=101)
    seq = hand.sequence(["pinch_index", "open"], hold_s=0.3, transition_s=0.5, camera="identity")
    th = PinchThresholds()
    act = np.array([pinch_activations(k, th)["index"] for k in seq.keypoints])
    assert act[0] == 1.0 and act[-1] == 0.0
    assert (np.diff(act) <= 1e-12).all()
    partial = (act > 0) & (act < 1)
    assert partial.any()  # graded, not a switch
    rt = Retargeter(_config(), hand_config)
    for k in seq.keypoints:
        rt.retarget_palm(k)
    fresh = Retargeter(_config(), hand_config)
    fresh.retarget_palm(seq.keypoints[-1])
    assert rt.info.activations == fresh.info.activations == dict.fromkeys(PINCH_FINGERS, 0.0)


def test_real_video_pinches_close_on_the_right_finger_open_and_fists_stay_open(
    tracked_hand_video, hand_config
):
    kp, _ = tracked_hand_video
    kp = np.asarray(kp, float)
    labels = yaml.safe_load(LABELS.read_text())
    rt = Retargeter(_config(), hand_config)
    rt.calibrate(kp)
    q = np.array([rt.retarget(k) for k in kp])
    pinch = _robot_pinch(q, rt)
    for finger, (a, b) in labels["pinches"].items():
        assert np.mean([p == finger for p in pinch[a : b + 1]]) >= 0.9, finger
    gaps = thumb_gaps_mm(q, rt)
    for kind, min_gap in (("open", 30.0), ("fist", 15.0)):
        frames = [t for a, b in labels[kind] for t in range(a, b + 1)]
        assert min(gaps[f][frames].min() for f in gaps) > min_gap, kind


def test_thresholds_come_from_the_config_and_bad_ones_are_named(tmp_path):
    preset = yaml.safe_load((CONFIGS / "default.yaml").read_text())["retargeter"]
    preset = preset["pinch_thresholds"]
    # the shipped preset states every threshold, and the code's defaults are the same numbers
    assert set(preset) == set(PinchThresholds.__dataclass_fields__)
    assert load_retarget_config().pinch_thresholds == PinchThresholds(**preset) == PinchThresholds()
    with pytest.raises(ValueError, match="shape_zero < shape_full"):
        RetargetConfig.from_dict({"pinch_thresholds": {"shape_zero": 2.0, "shape_full": 1.0}})
    with pytest.raises(ValueError, match="close < open"):
        RetargetConfig.from_dict({"pinch_thresholds": {"close": 0.3}})
    with pytest.raises(ValueError, match="finite"):
        RetargetConfig.from_dict({"pinch_thresholds": {"nearest_zero": float("inf")}})
