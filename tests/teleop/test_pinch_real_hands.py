"""Pinch recognition on real people's tracked hands: a fixed subset of the ASL development
photos (tests/conftest.py), tracked by MediaPipe and retargeted as one stream of people."""

from __future__ import annotations

import numpy as np

from dexhand.teleop import asl_photos
from dexhand.teleop.pinch import explain, hand_size
from dexhand.teleop.retarget.config import load_retarget_config

# Per digit, the share of the subset's 16 photos whose robot pinch must be right (14 of 16 is
# 0.875). Measured on this subset: 100 / 100 / 94 % on ASL 9 / 8 / 7, 94 % on 2 and 1, 100 %
# on the others; with the behind ramp of before (0.025-0.05) on top: 81 / 94 / 81 %.
# On the whole development split: 99 / 94 / 94 %, negatives 96-100 % (README).
FLOORS = {9: 0.875, 8: 0.875, 7: 0.875, 6: 0.875, 5: 1.0, 4: 1.0, 3: 0.875, 2: 0.875, 1: 0.875}


def _config():
    cfg = load_retarget_config()
    cfg.max_time_ms = 1e4  # a loaded test machine must not cut solves short
    return cfg


def test_each_real_handshape_gets_the_right_robot_pinch(tracked_asl_subset, hand_config):
    paths, digits, kp = tracked_asl_subset
    assert np.isfinite(kp[:, -1]).all()  # MediaPipe finds every hand of the subset
    conf = asl_photos.confusion(asl_photos.robot_pinches(kp, _config(), hand_config), digits)
    below = {row: r["right"] for row, r in conf.items() if r["right"] < FLOORS[int(row[-1])]}
    assert below == {}, conf


def test_real_ring_pinches_lie_behind_the_thumb_and_still_pinch(tracked_asl_subset):
    """The case the old behind gate lost: real ring pinches whose fingertip lies back from the
    thumb tip along the hand's axis still get a full shape gate, carried by margin and reach."""
    _, digits, kp = tracked_asl_subset
    th = load_retarget_config().pinch_thresholds
    size = float(np.median([hand_size(k) for k in kp.reshape(-1, 21, 3)]))
    rings = [explain(k, "ring", th, size) for k in kp[digits == 7, -1]]
    behind = [w for w in rings if w["behind"] >= 0.025]
    assert behind, "no ring pinch of the subset lies behind (pick another subset)"
    assert np.mean([w["shape"] > 0.9 for w in behind]) >= 0.75
    assert all(w["margin_logit"] + w["reach_logit"] > abs(w["behind_logit"]) for w in rings)
