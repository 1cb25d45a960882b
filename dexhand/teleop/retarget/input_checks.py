"""Checks of a keypoint sequence before it drives the hand: a detected hand, the right chirality."""

from __future__ import annotations

import math

import numpy as np

from dexhand.errors import DexHandUserError
from dexhand.teleop.hand_pose import check_hand
from dexhand.teleop.palm_frame import palm_side

# Chirality (palm_frame.palm_side, palm sizes): a real right hand measures +0.38 (median) as a
# right hand and -0.38 as a left, an open synthetic hand +0.10; a sequence contradicts --hand
# when its median is below -CHIRALITY_MARGIN and CHIRALITY_SHARE of its frames are negative.
CHIRALITY_MARGIN = 0.05
CHIRALITY_SHARE = 0.75
CHIRALITY_WINDOW = 30  # live: detected frames voted on before the one warning


class HandInputError(DexHandUserError, ValueError):
    """Keypoints that cannot drive the hand as asked: none detected, or the other hand."""


class ChiralityError(HandInputError):
    """The keypoints are of the other hand than the one asked for."""


def check_keypoints(keypoints: np.ndarray, hand: str, source: str = "keypoints") -> dict:
    """Check a (T, 21, 3) sequence before retargeting it; returns the measures.

    Raises :class:`HandInputError` when no frame has a hand (every row NaN: the output would
    be T rows of the start pose), :class:`ChiralityError` when the hand's chirality contradicts
    ``hand`` (a left hand read as a right one gives plausible angles that are simply wrong).
    """
    check_hand(hand)
    kp = np.asarray(keypoints, dtype=float).reshape(-1, 21, 3)
    if len(kp) == 0:
        raise HandInputError(f"{source}: no frames to retarget")
    detected = np.isfinite(kp).all(axis=(1, 2))
    if not detected.any():
        raise HandInputError(
            f"{source}: no frame has a detected hand (all {len(kp)} frames are NaN); track the "
            "video again and check that it shows the hand"
        )
    side = np.asarray(palm_side(kp[detected], hand), dtype=float).reshape(-1)
    side = side[np.isfinite(side)]
    median = float(np.median(side)) if len(side) else math.nan
    negative = float(np.mean(side < 0)) if len(side) else math.nan
    if median < -CHIRALITY_MARGIN and negative >= CHIRALITY_SHARE:
        other = "left" if hand == "right" else "right"
        raise ChiralityError(
            f"{source}: these keypoints are of a {other} hand (the fingers curl behind the palm "
            f"of a {hand} hand in {negative:.0%} of the detected frames, median "
            f"{median:+.2f} palm sizes), but the hand is {hand!r}: pass --hand {other}"
        )
    return {
        "frames": len(kp),
        "detected": int(detected.sum()),
        "palm_side_median": median,
        "palm_side_negative": negative,
    }
