"""Pinch anchors: a person's pinch of a finger lands on the robot's pinch place of that finger.

Why they exist: the robot's thumb meets its ring fingertip only with the ring abducted about
70 degrees, over the thumb side of the palm (the pinch_object ring place); a human ring pinch
meets over the ring side, so without anchors no human pose retargets to that pinch.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dexhand.teleop.keypoints import DIGIT_KEYPOINTS, TIPS
from dexhand.teleop.retarget.config import PinchAnchor, RetargetConfig, load_retarget_config
from dexhand.teleop.retarget.terms import ANCHOR_FULL, anchor_moves, anchor_pinches

PLACE = (90.0, 60.0, 130.0)
USUAL = (100.0, -20.0, 160.0)
PLACES = {"ring": (PLACE, USUAL)}


def _pinching_keypoints(mid: tuple[float, ...], gap: float = 12.0) -> list:
    """Keypoints (mm) whose thumb and ring tips meet around ``mid``, ``gap`` apart along z."""
    kp = np.zeros((21, 3))
    for i, k in enumerate(DIGIT_KEYPOINTS["ring"]):
        kp[k] = np.asarray(mid) + [0.0, 0.0, gap / 2 + 8.0 * (3 - i)]
    for i, k in enumerate(DIGIT_KEYPOINTS["thumb"]):
        kp[k] = np.asarray(mid) - [0.0, 0.0, gap / 2 + 8.0 * (3 - i)]
    return kp.tolist()


def _mid(kp: list) -> np.ndarray:
    return 0.5 * (np.asarray(kp[TIPS["ring"]]) + np.asarray(kp[TIPS["thumb"]]))


def test_a_usual_pinch_lands_on_the_place_and_a_moved_one_moves_by_the_gain():
    usual = anchor_pinches(_pinching_keypoints(USUAL), {"ring": 1.0}, PLACES, 0.5, 1e-3)
    np.testing.assert_allclose(_mid(usual), PLACE, atol=1e-9)
    d = np.array([6.0, -4.0, 10.0])
    moved = anchor_pinches(_pinching_keypoints(tuple(USUAL + d)), {"ring": 1.0}, PLACES, 0.5, 1e-3)
    np.testing.assert_allclose(_mid(moved) - PLACE, 0.5 * d, atol=1e-9)
    # the two digits move together: the thumb-to-fingertip vector (the pinch terms) is kept
    before = _pinching_keypoints(tuple(USUAL + d))
    gap = [np.subtract(k[TIPS["ring"]], k[TIPS["thumb"]]) for k in (before, moved)]
    np.testing.assert_allclose(gap[0], gap[1], atol=1e-9)


def test_the_move_grows_with_the_activation_and_spares_the_other_digits():
    kp = _pinching_keypoints(USUAL)
    assert anchor_pinches(kp, {"ring": 1e-4}, PLACES, 0.5, 1e-3) is kp  # below the floor
    half = anchor_moves(kp, {"ring": ANCHOR_FULL / 2}, PLACES, 0.5, 1e-3)
    full = anchor_moves(kp, {"ring": ANCHOR_FULL}, PLACES, 0.5, 1e-3)
    np.testing.assert_allclose(np.multiply(full["ring"], 0.5), half["ring"], atol=1e-9)
    assert anchor_moves(kp, {"ring": 1.0}, PLACES, 0.5, 1e-3) == full  # whole from ANCHOR_FULL
    moved = anchor_pinches(kp, {"ring": 1.0}, PLACES, 0.5, 1e-3)
    for digit in ("index", "middle", "pinky"):
        for k in DIGIT_KEYPOINTS[digit]:
            assert moved[k] == kp[k]


def test_a_human_ring_pinch_retargets_to_the_robots_ring_pinch(hand_config):
    """The synthetic people's ring pinches (true 3-D keypoints, not MediaPipe's) land within
    20 mm of the robot's ring place (their tips' midpoint: 10-16 mm measured, over 40 mm
    without anchors), with the ring abducted toward the thumb as only the robot's pinch
    needs."""
    from dexhand.people.synthetic_hand import SyntheticHand
    from dexhand.teleop.pinch import hand_size
    from dexhand.teleop.retarget.retargeter import Retargeter

    cfg = load_retarget_config()  # the anchors alone (with postures: test_pinch_postures.py)
    cfg.pinch_postures = None
    place = np.asarray(cfg.pinch_anchors["ring"].robot_mm)
    ring = [c.name for c in hand_config.chains].index("ring")
    for anchored, near in ((True, 20.0), (False, None)):
        for seed in range(4):
            hand = SyntheticHand(seed)
            size = hand_size(hand.keypoints("open"))
            c = dataclasses.replace(cfg, human_size=size, max_time_ms=1e4)
            if not anchored:
                c = dataclasses.replace(c, pinch_anchors=None)
            rt = Retargeter(c, hand_config)
            for _ in range(8):
                q = rt.retarget(hand.keypoints("pinch_ring"), "right")
            pts = rt.robot_points(q)
            miss = np.linalg.norm(0.5 * (pts["ring"][4] + pts["thumb"][4]) - place)
            abducted = np.degrees(q[4 * ring + 1])
            if anchored:
                assert miss < near and abducted > 50.0, (seed, miss, abducted)
            else:
                assert miss > 40.0, (seed, miss)


def test_the_packaged_anchors_are_the_pinch_object_places():
    from dexhand.robots.sim.objects import PINCH_PLACES

    anchors = load_retarget_config().pinch_anchors
    assert set(anchors) == set(PINCH_PLACES)
    for finger, place in PINCH_PLACES.items():
        np.testing.assert_allclose(anchors[finger].robot_mm, np.multiply(place, 1000.0))


@pytest.mark.parametrize(
    "bad",
    [
        {"pinky": {"robot_mm": [0, 0, 0], "human": [0, 0, 0]}},
        {"ring": {"robot_mm": [0, 0], "human": [0, 0, 0]}},
        {"ring": {"robot_mm": [0, 0, float("nan")], "human": [0, 0, 0]}},
        {"ring": [0, 0, 0]},
    ],
)
def test_bad_anchors_name_the_finger(bad):
    with pytest.raises(ValueError, match="pinch_anchors"):
        RetargetConfig.from_dict({"pinch_anchors": bad})


def test_anchors_round_trip_through_a_dict():
    cfg = load_retarget_config()
    again = RetargetConfig.from_dict(cfg.to_dict())
    assert again.pinch_anchors == cfg.pinch_anchors
    assert isinstance(again.pinch_anchors["index"], PinchAnchor)
    with pytest.raises(ValueError, match="pinch_anchor_gain"):
        RetargetConfig.from_dict({"pinch_anchor_gain": 1.5})
