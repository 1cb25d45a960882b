"""Pinch recognition on real people's tracked hands: a fixed subset of the ASL development
photos (tests/conftest.py), tracked by MediaPipe and retargeted as one stream of people."""

from __future__ import annotations

import numpy as np
import pytest

from dexhand.teleop import asl_photos
from dexhand.teleop.pinch import explain, hand_size
from dexhand.teleop.retarget.config import load_retarget_config
from dexhand.teleop.retarget.metrics import thumb_gaps_mm
from dexhand.teleop.retarget.retargeter import Retargeter

# Per digit, the share of the subset's 16 photos whose robot pinch must be right (14 of 16 is
# 0.875). Measured on this subset: 100 / 100 / 94 % on ASL 9 / 8 / 7, 94 % on 2, 100 % on
# the others; with the behind ramp of before (0.025-0.05) on top: 81 / 94 / 81 %.
# On the whole development split: 100 / 98 / 98 %, negatives 96-100 % (docs/real-hand.md).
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
    thumb tip along the hand's axis still get a full shape gate, and ``behind`` is never the
    input that moves a ring pinch's shape logit most (subset: |share| <= 0.12, the largest
    shares margin, reach and the fingertip's height in front of the thumb tip, up to 1.2)."""
    _, digits, kp = tracked_asl_subset
    th = load_retarget_config().pinch_thresholds
    inputs = th.model().inputs
    size = float(np.median([hand_size(k) for k in kp.reshape(-1, 21, 3)]))
    rings = [explain(k, "ring", th, size) for k in kp[digits == 7, -1]]
    behind = [w for w in rings if w["behind"] >= 0.025]
    assert behind, "no ring pinch of the subset lies behind (pick another subset)"
    assert np.mean([w["shape"] > 0.9 for w in behind]) >= 0.75
    for w in rings:
        top = max(inputs, key=lambda n: abs(w[f"{n}_share"]))
        assert top != "behind", w


# Ten real hands of the development split, then a ring pinch (ASL 7), in the order the split's
# stream shows them: the warm start from those hands holds the pinch group in a local minimum
# with the ring 35 mm from the thumb, where a solve from the open hand closes it to about 1 mm.
AFTER_OTHER_PEOPLE = ("4/IMG_5954", "9/IMG_5455", "1/IMG_4349", "7/IMG_5082", "2/IMG_5076",
                      "3/IMG_5500", "9/IMG_5084", "1/IMG_1170", "6/IMG_1256", "3/IMG_5789",
                      "7/IMG_4146")  # fmt: skip


def test_a_pinch_after_other_peoples_hands_is_not_held_short_by_the_warm_start(hand_config):
    paths = [asl_photos.ASL_DEV / f"{name}.JPG" for name in AFTER_OTHER_PEOPLE]
    if not all(p.is_file() for p in paths):
        pytest.skip(f"ASL photos not found at {asl_photos.ASL_DEV}")
    kp = asl_photos.tracked(paths, cache=None).reshape(-1, 21, 3)
    for postures in (None, _config().pinch_postures):  # the restart alone, then as packaged
        cfg = _config()
        cfg.pinch_postures = postures
        rt = Retargeter(cfg, hand_config)
        rt.calibrate(kp)
        q = [rt.retarget(k) for k in kp][-1]
        gaps = thumb_gaps_mm(q[None], rt)
        assert gaps["ring"][0] < asl_photos.CLOSED_MM, (postures, gaps)
        assert min(gaps["index"][0], gaps["middle"][0]) > asl_photos.CLOSED_MM, (postures, gaps)
        if postures is None:
            assert rt.info.restarts >= 1  # it was the second solve that closed it
