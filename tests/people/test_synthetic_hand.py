"""The synthetic human hand: real pinch/open/fist geometry, smooth, seeded, varied, streamable."""

from __future__ import annotations

import numpy as np
import pytest

from dexhand.people.synthetic_hand import GESTURES, PINCH_FINGER, TRANSITION, SyntheticHand
from dexhand.people.synthetic_source import SyntheticSource
from dexhand.teleop.keypoints import thumb_tip_distances
from dexhand.teleop.palm_frame import to_palm
from dexhand.teleop.sources import make_source

SEEDS = range(6)


@pytest.fixture(scope="module")
def hands():
    return [SyntheticHand(seed=s) for s in SEEDS]


def test_pinches_touch_and_open_hands_stay_open(hands):
    for hand in hands:
        for gesture, finger in PINCH_FINGER.items():
            d = thumb_tip_distances(hand.keypoints(gesture))
            assert d[finger] < 0.008, (hand.seed, gesture, d[finger])
            others = [d[f] for f in ("index", "middle", "ring") if f != finger]
            assert min(others) > 0.025, (hand.seed, gesture, others)  # only that finger
        assert min(thumb_tip_distances(hand.keypoints("open")).values()) > 0.05


def test_fist_curls_every_finger(hands):
    for hand in hands:
        open_kp, fist_kp = hand.keypoints("open"), hand.keypoints("fist")
        for tip in (8, 12, 16, 20):
            reach_open = np.linalg.norm(open_kp[tip] - open_kp[0])
            reach_fist = np.linalg.norm(fist_kp[tip] - fist_kp[0])
            assert reach_fist < 0.65 * reach_open, (hand.seed, tip)
        # no pinch in a fist: the thumb rests on the middle phalanges, not on a fingertip
        assert min(thumb_tip_distances(fist_kp)[f] for f in ("index", "middle", "ring")) > 0.02


def test_sizes_vary_like_human_hands(hands):
    lengths = np.array([h.shape.length for h in hands])
    assert ((0.155 < lengths) & (lengths < 0.225)).all()  # adult wrist-to-middle-tip range
    assert np.std(lengths) > 0.003  # not one hand repeated
    assert SyntheticHand(seed=0, scale=1.1).shape.length > SyntheticHand(seed=0).shape.length


def test_seeded_and_mirrored():
    a, b = SyntheticHand(seed=7), SyntheticHand(seed=7)
    np.testing.assert_array_equal(a.sequence(cycles=1).keypoints, b.sequence(cycles=1).keypoints)
    assert not np.allclose(a.keypoints("open"), SyntheticHand(seed=8).keypoints("open"))
    left = SyntheticHand(seed=7, hand="left")
    for g in GESTURES:
        np.testing.assert_allclose(to_palm(left.keypoints(g), "left"), to_palm(a.keypoints(g)),
                                   atol=1e-12)  # fmt: skip


def test_sequence_labels_and_smooth_transitions():
    hand = SyntheticHand(seed=2)
    order = ["open", "pinch_index", "fist", "pinch_ring", "open"]
    seq = hand.sequence(order, fps=30, hold_s=0.5, transition_s=0.4, camera="random", motion=1.0)
    assert len(seq) == 5 * 15 + 4 * 12
    assert seq.labels[0] == "open" and seq.labels[15] == TRANSITION and seq.labels[27] == order[1]
    # the camera pose is a proper rigid transform that maps the palm-frame hand into the view
    local = np.array([hand.keypoints(g) for g in seq.labels[:15]])
    pose = seq.camera_from_palm[:15]
    recon = np.einsum("tij,tkj->tki", pose[:, :3, :3], local) + pose[:, None, :3, 3]
    np.testing.assert_allclose(recon, seq.keypoints[:15], atol=1e-12)
    # smooth: no keypoint jumps more than 2.5 cm between frames at 30 fps (tips move fastest),
    # and the gesture itself (palm frame) changes gradually through a transition
    step = np.linalg.norm(np.diff(seq.keypoints, axis=0), axis=-1).max()
    assert step < 0.025
    palm = to_palm(seq.keypoints)
    d = thumb_tip_distances(palm)["index"][14:28]  # open -> pinch_index
    assert d[0] > 0.05 and d[-1] < 0.008 and (np.diff(d) < 1e-9).all()


def test_source_streams_labelled_poses_with_dropout():
    src = make_source("synthetic:4", dropout=0.2, noise_m=0.0)
    assert isinstance(src, SyntheticSource)
    src.connect()
    poses = [src.read() for _ in range(300)]
    lost = [p for p in poses if not p.detected]
    assert 30 < len(lost) < 90
    assert all(np.isnan(p.keypoints).all() and p.confidence == 0.0 for p in lost)
    seen = [p for p in poses if p.detected]
    assert all(p.keypoints.shape == (21, 3) and np.isfinite(p.keypoints).all() for p in seen)
    stamps = np.array([p.timestamp for p in poses])
    np.testing.assert_allclose(np.diff(stamps), 1 / 30)
    assert src.label in (*GESTURES, TRANSITION)
    with pytest.raises(ValueError, match="unknown gesture 'wave'"):
        SyntheticHand(seed=0).sequence(["open", "wave"])
    with pytest.raises(ValueError, match="hand must be 'right' or 'left'"):
        SyntheticHand(hand="middle")
