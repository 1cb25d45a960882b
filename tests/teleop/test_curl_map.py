"""The grasp-depth mapping: a person's deep curl makes the robot's deep curl.

Why it exists: this robot's fingers curl back over its palm (grasp_hold plans put the tips
33-47 mm from the wrist) where a scaled human finger cannot reach (93-126 mm at the end of a
person's range of motion), so without it a closing hand left the robot short of the object.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dexhand.people.hand_model import FINGER_ROM, HandAngles, HandShape, finger_points, hand_points
from dexhand.teleop.keypoints import DIGIT_KEYPOINTS, TIPS
from dexhand.teleop.palm_frame import to_palm
from dexhand.teleop.retarget.config import RetargetConfig, load_retarget_config
from dexhand.teleop.retarget.curl import finger_angles
from dexhand.teleop.retarget.retargeter import Retargeter
from dexhand.teleop.retarget.terms import ANCHOR_FULL

SHAPE = HandShape.sample(np.random.default_rng(3))
SIZE = 1000 * SHAPE.length  # the hand size in the keypoints' mm (wrist to middle tip, flat)


def _hand(curl_deg: tuple[float, float, float, float]) -> np.ndarray:
    """Keypoints (21, 3) m of a right hand, palm frame: index, middle and ring at ``curl_deg``
    (mcp_flex, mcp_abd, pip, dip), the thumb and the pinky relaxed."""
    a = np.radians(curl_deg)
    fingers = {f: a.copy() for f in ("index", "middle", "ring")}
    fingers["pinky"] = np.radians([10.0, 0.0, 10.0, 5.0])
    return hand_points(SHAPE, HandAngles(fingers, np.radians([0.0, 0.0, 5.0, 5.0])))


def _solve(cfg: RetargetConfig, kp: np.ndarray, frames: int = 40) -> np.ndarray:
    """Degrees after ``frames`` solves of the same keypoints from the open hand."""
    rt = Retargeter(dataclasses.replace(cfg, human_size=None))
    rt.reset()
    for _ in range(frames):
        q = rt.retarget(kp, "right")
    return np.degrees(q)


def test_the_finger_angles_read_from_keypoints_are_the_hand_models():
    rng = np.random.default_rng(0)
    for finger in ("index", "middle", "ring"):
        for _ in range(20):
            a = rng.uniform(FINGER_ROM[0], FINGER_ROM[1])
            a[0] = abs(a[0])  # hyperextension reads as positive bend
            flex, splay, pip, dip = finger_angles(finger_points(SHAPE, finger, a).tolist())
            np.testing.assert_allclose([flex, pip, dip], a[[0, 2, 3]], atol=1e-9)
            # the splay is the model's rest splay plus the abduction (hand_model._SPLAY)
            rest = {"index": 0.10, "middle": 0.0, "ring": -0.10}[finger]
            assert splay == pytest.approx(rest + a[1], abs=1e-9)


def test_a_deep_curl_reaches_the_robots_deep_curl_and_stops_short_without_the_map():
    cfg = load_retarget_config()
    assert cfg.curl_follow_deg is not None  # the packaged default maps deep curls
    grasp = (75.0, 0.0, 90.0, 70.0)  # 235 degrees of curl: past the ramp
    kp = _hand(grasp)
    mapped = _solve(cfg, kp)
    plain = _solve(dataclasses.replace(cfg, curl_follow_deg=None), kp)
    # the robot's fingertips are where the mapped joints put them (the angles the tracker's
    # keypoints show in the palm frame, each flexion scaled by robot range / human range,
    # 100/90, 1, 100/80; the abduction the splay less the rest splay, times the gain)
    palm = to_palm(kp, "right")
    rt = Retargeter(cfg)
    got = rt.robot_points(np.radians(mapped))
    short = rt.robot_points(np.radians(plain))
    for finger in ("index", "middle", "ring"):
        angles = finger_angles(palm[list(DIGIT_KEYPOINTS[finger])].tolist())
        want = np.zeros(16)
        want[rt.slices[finger]] = rt.curl.robot_angles(finger, angles)
        tip = rt.robot_points(want)[finger][4]
        assert np.linalg.norm(got[finger][4] - tip) < 3.0
        assert np.linalg.norm(short[finger][4] - tip) > 40.0  # where the plain solve stops
        gains = np.array([100 / 90, 1.0, 100 / 80])
        flex = np.degrees(want[rt.slices[finger]])[[0, 2, 3]]
        read = np.degrees(np.array(angles)[[0, 2, 3]])
        np.testing.assert_allclose(read, np.array(grasp)[[0, 2, 3]], atol=12.0)
        np.testing.assert_allclose(flex, np.minimum(gains * read, 100.0), atol=1e-9)
    # without the map the same hand leaves the MCPs at less than half the flexion
    assert plain[[0, 4, 8]].max() < 45.0
    assert mapped[[0, 4, 8]].min() > 65.0


def test_below_the_ramp_and_in_a_pinch_the_targets_are_the_persons():
    cfg = load_retarget_config()
    rt = Retargeter(cfg)
    curl = rt.curl
    start, full = cfg.curl_follow_deg
    assert curl.weight(np.radians(start)) == 0.0 and curl.weight(np.radians(full)) == 1.0
    assert 0.0 < curl.weight(np.radians(0.5 * (start + full))) < 1.0
    # an open hand (13 degrees of curl) moves no keypoint, and a curl in the ramp moves none
    # once the fingers pinch
    kp = (_hand((5.0, 0.0, 5.0, 3.0)) * 1000).tolist()
    assert curl.apply(kp, {}, SIZE) is kp
    third = (start + full) / 6
    kp = (_hand((third, 3.0, third, third)) * 1000).tolist()
    assert curl.apply(kp, {}, SIZE) is not kp
    assert curl.apply(kp, dict.fromkeys(("index", "middle", "ring"), ANCHOR_FULL), SIZE) is kp
    # a deeply curled finger that pinches keeps its own targets (the anchors' job)
    kp = (_hand((75.0, 0.0, 90.0, 70.0)) * 1000).tolist()
    moved = curl.apply(kp, {"ring": ANCHOR_FULL}, SIZE)
    ring = DIGIT_KEYPOINTS["ring"]
    assert all(moved[k] == kp[k] for k in ring)
    assert all(moved[k] != kp[k] for k in DIGIT_KEYPOINTS["middle"][1:])
    half = curl.apply(kp, {"ring": ANCHOR_FULL / 2}, SIZE)
    np.testing.assert_allclose(
        np.subtract([half[k] for k in ring], [kp[k] for k in ring]),
        0.5 * np.subtract([curl.apply(kp, {}, SIZE)[k] for k in ring], [kp[k] for k in ring]),
        atol=1e-9,
    )


def test_a_curled_finger_near_the_thumb_tip_is_spared():
    """A loose "O" or a pinch in the making: the blend would bring the robot's fingertip onto
    the robot's thumb (a robot pinch the person does not make)."""
    curl = Retargeter(load_retarget_config()).curl
    kp = (_hand((75.0, 0.0, 90.0, 70.0)) * 1000).tolist()
    thumb, index = TIPS["thumb"], TIPS["index"]
    assert curl.spared(kp, {}, SIZE)["index"] == 0.0  # the thumb is away
    near = [list(p) for p in kp]
    near[thumb] = list(np.add(kp[index], [0.0, 0.0, 0.15 * SIZE]))  # 0.15 hand sizes apart
    spare = curl.spared(near, {}, SIZE)
    assert spare["index"] == 1.0 and spare["ring"] == 0.0
    moved = curl.apply(near, {}, SIZE)
    assert all(moved[k] == near[k] for k in DIGIT_KEYPOINTS["index"])
    assert all(moved[k] != near[k] for k in DIGIT_KEYPOINTS["ring"][1:])


@pytest.mark.parametrize("bad", [[200.0, 150.0], [10.0], [-5.0, 100.0], [100.0, float("nan")]])
def test_a_bad_curl_ramp_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="curl_follow_deg"):
        RetargetConfig.from_dict({"curl_follow_deg": bad})
