"""Human pinch detection for the retargeter: how strongly the thumb pinches each finger.

A pinch is a graded *activation* in [0, 1] per finger (index, middle, ring), the product of
three smooth ramps, so the robot closes and opens continuously and no hysteresis state can keep
it closed after the human lets go:

* **distance**: the human thumb-tip-to-fingertip distance, as a fraction of the hand size,
  is 1 below ``close`` and 0 above ``open``;
* **nearest**: that distance divided by the thumb's distance to the nearest *other* fingertip
  (the pinky included, which the robot lacks) is 1 below ``nearest_full`` and 0 above
  ``nearest_zero``, so a thumb on the pinky or between two fingers does not grab a neighbour;
* **extended**: the fingertip's distance to the wrist over the finger's length (1 when
  straight, about 0.35-0.55 in a fist) is 0 below ``tuck_zero`` and 1 above ``tuck_full``. In a
  fist the thumb lies over the curled fingers near their tips; this gate keeps that from
  being read as a pinch.

The retargeter turns an activation ``a`` into a thumb-to-fingertip term whose target is the
human vector shrunk by ``1 - a`` and whose weight grows with ``a``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from dexhand.teleop.keypoints import (
    DIGIT_KEYPOINTS,
    SIZE_PATH,
    WRIST,
    thumb_tip_distances,
)

PINCH_FINGERS = ("index", "middle", "ring")  # the pinky only competes (the robot lacks it)


@dataclass(frozen=True)
class PinchThresholds:
    """Ramp ends of the three gates (fractions; see the module docstring)."""

    close: float = 0.20
    open: float = 0.27
    nearest_full: float = 0.8
    nearest_zero: float = 1.0
    tuck_zero: float = 0.57
    tuck_full: float = 0.63

    def validate(self, source: str = "pinch thresholds") -> None:
        pairs = {
            "close < open": self.close < self.open,
            "nearest_full < nearest_zero": self.nearest_full < self.nearest_zero,
            "tuck_zero < tuck_full": self.tuck_zero < self.tuck_full,
        }
        bad = [k for k, ok in pairs.items() if not ok]
        if bad or min(self.close, self.nearest_full, self.tuck_zero) <= 0:
            raise ValueError(f"{source}: need positive thresholds with {', '.join(pairs)}")


def _ramp_down(x: float, full: float, zero: float) -> float:
    """1 at or below ``full``, 0 at or above ``zero``, smoothstep in between."""
    s = min(1.0, max(0.0, (zero - x) / (zero - full)))
    return s * s * (3.0 - 2.0 * s)


def hand_size(kp: np.ndarray | list) -> float:
    """Length (m) of the wrist -> middle fingertip path through the joints."""
    pts = kp.tolist() if isinstance(kp, np.ndarray) else kp
    return sum(math.dist(pts[a], pts[b]) for a, b in itertools.pairwise(SIZE_PATH))


def extension(kp: np.ndarray | list, finger: str) -> float:
    """Fingertip-to-wrist distance over the finger's joint-path length from the wrist."""
    pts = kp.tolist() if isinstance(kp, np.ndarray) else kp
    path = (WRIST, *DIGIT_KEYPOINTS[finger])
    length = sum(math.dist(pts[a], pts[b]) for a, b in itertools.pairwise(path))
    return math.dist(pts[path[-1]], pts[WRIST]) / max(length, 1e-9)


def thumb_distances(kp: np.ndarray | list, size: float | None = None) -> dict[str, float]:
    """Thumb-tip-to-fingertip distances over the hand size, for all four fingers."""
    pts = kp.tolist() if isinstance(kp, np.ndarray) else kp
    size = hand_size(pts) if size is None else size
    scale = 1.0 / max(size, 1e-9)
    return {f: d * scale for f, d in thumb_tip_distances(pts).items()}


def pinch_activations(
    kp: np.ndarray | list, thresholds: PinchThresholds, size: float | None = None
) -> dict[str, float]:
    """Activation in [0, 1] of a thumb pinch on index, middle and ring (MediaPipe (21, 3)).

    ``size``: the human hand size (m), by default this frame's :func:`hand_size`.
    """
    th = thresholds
    pts = kp.tolist() if isinstance(kp, np.ndarray) else kp
    dist = thumb_distances(pts, size)
    out = {}
    for f in PINCH_FINGERS:
        a = _ramp_down(dist[f], th.close, th.open)
        if a > 0.0:
            nearest_other = min(d for g, d in dist.items() if g != f)
            a *= _ramp_down(dist[f] / max(nearest_other, 1e-9), th.nearest_full, th.nearest_zero)
        if a > 0.0:
            a *= 1.0 - _ramp_down(extension(pts, f), th.tuck_zero, th.tuck_full)
        out[f] = a
    return out
