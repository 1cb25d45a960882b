"""The human palm frame: rigid-motion invariance, left/right, conventions, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexhand.people.synthetic_hand import GESTURES, SyntheticHand
from dexhand.teleop.palm_frame import palm_frame, palm_size, to_palm


@pytest.fixture(scope="module")
def hands():
    return SyntheticHand(seed=3), SyntheticHand(seed=3, hand="left")


def _rigid(kp: np.ndarray, seed: int, mirror: bool = False) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rot = Rotation.random(random_state=seed).as_matrix()
    if mirror:
        rot = rot @ np.diag([1.0, 1.0, -1.0])
    return kp @ rot.T + rng.normal(0, 0.5, 3)


def test_rigid_motion_invariance(hands):
    right, _ = hands
    for i, g in enumerate(GESTURES):
        kp = right.keypoints(g)
        ref = to_palm(kp)
        for seed in range(5):
            np.testing.assert_allclose(to_palm(_rigid(kp, 10 * i + seed)), ref, atol=1e-12)


def test_axes_follow_the_robot_convention(hands):
    right, _ = hands
    kp = to_palm(right.keypoints("open"))
    np.testing.assert_allclose(kp[0], 0.0, atol=1e-15)  # origin at the wrist
    assert kp[9, 0] == pytest.approx(0.0, abs=1e-12) and kp[9, 1] == pytest.approx(0, abs=1e-12)
    assert kp[9, 2] > 0.08  # +z toward the middle MCP
    assert kp[4, 1] > 0.05 and kp[20, 1] < -0.03  # +y toward the thumb
    fist = to_palm(right.keypoints("fist"))
    assert (fist[[8, 12, 16, 20], 0] > 0.02).all()  # curled fingertips in front of the palm: +x
    rot, _ = palm_frame(right.keypoints("open"))
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)


def test_left_hand_maps_onto_the_right(hands):
    right, left = hands
    for i, g in enumerate(GESTURES):
        ref = to_palm(right.keypoints(g), "right")
        kp_left = _rigid(left.keypoints(g), i)
        np.testing.assert_allclose(to_palm(kp_left, "left"), ref, atol=1e-12)
        # a mirror image of the left hand (a selfie view) is a right hand again
        np.testing.assert_allclose(to_palm(_rigid(kp_left, i + 7, mirror=True)), ref, atol=1e-12)
        # the wrong handedness flips the palm normal: fingertips end up behind the palm
        wrong = to_palm(kp_left, "right")
        np.testing.assert_allclose(wrong[:, 0], -ref[:, 0], atol=1e-12)
    rot, _ = palm_frame(left.keypoints("open"), "left")
    assert np.linalg.det(rot) == pytest.approx(-1.0)


def test_scale_and_batches_are_the_single_frame_result(hands):
    right, _ = hands
    seq = right.sequence(cycles=1, hold_s=0.2, transition_s=0.1, camera="random")
    kp = seq.keypoints[::9]
    for hand in ("right", "left"):
        one = np.array([to_palm(k, hand) for k in kp])
        np.testing.assert_allclose(to_palm(kp, hand), one, atol=1e-15)
        np.testing.assert_allclose(to_palm(kp, hand, 1570.0), 1570.0 * one, rtol=1e-12, atol=1e-12)
        rot, origin = palm_frame(kp, hand)
        assert rot.shape == (len(kp), 3, 3)
        np.testing.assert_allclose(np.einsum("tki,tij->tkj", kp - origin[:, None], rot), one,
                                   atol=1e-12)  # fmt: skip
    # the batch may have any leading shape
    grid = to_palm(kp[:4].reshape(2, 2, 21, 3))
    np.testing.assert_allclose(grid.reshape(4, 21, 3), to_palm(kp[:4]), atol=1e-15)
    assert np.isnan(to_palm(np.zeros((21, 3)))).all()  # degenerate: NaN, no exception


def test_batches_nan_and_errors(hands):
    right, _ = hands
    seq = right.sequence(cycles=1, hold_s=0.2, transition_s=0.1)
    batch = to_palm(seq.keypoints)
    assert batch.shape == seq.keypoints.shape
    np.testing.assert_allclose(batch[5], to_palm(seq.keypoints[5]), atol=1e-12)
    sizes = palm_size(seq.keypoints)
    assert sizes.shape == (len(seq),) and np.ptp(sizes) < 1e-9  # the palm is rigid
    lost = np.full((21, 3), np.nan)
    assert np.isnan(to_palm(lost)).all()
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 21, 3\)"):
        to_palm(np.zeros((20, 3)))
    with pytest.raises(ValueError, match="hand must be 'right' or 'left'"):
        to_palm(right.keypoints("open"), "both")
