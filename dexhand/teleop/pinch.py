"""Human pinch detection for the retargeter: how strongly the thumb pinches each finger.

A pinch is a graded *activation* in [0, 1] per finger (index, middle, ring): the product of
five smooth ramps on the hand's geometry in this frame only (no state, so no hysteresis can
keep a pinch after the release, and no lag). Every length is a fraction of the hand size
(wrist to middle fingertip through the joints), so a child's hand and an adult's read alike.
For finger ``f`` with ``d_g`` the thumb-tip-to-fingertip distance of finger ``g``:

1. **distance**: ``d_f`` is 1 below ``close`` and 0 above ``open``.
2. **nearest**: ``d_f`` over the nearest *other* tip (the pinky included, which the robot
   lacks) is 1 below ``nearest_full``, 0 above ``nearest_zero``: which finger is closest.
3. **margin**: that other tip's distance minus ``d_f`` is 0 below ``margin_zero``, 1 above
   ``margin_full``: by how much. A loose "O" holds the thumb as near the middle tip as the
   index tip; a thumb resting on folded fingers is near several tips at once (tracker-like
   counting poses: half of those passing the other gates below 0.07). A real pinch has the
   other tips a clear step further (0.084-0.3 on the shared video, above 0.07 in 99.5 % of
   the synthetic pinches, tracked or not).
4. **extension**: the fingertip's distance to the wrist over the finger's length (1 when
   straight, 0.33-0.57 folded) is 0 below ``tuck_zero`` and 1 above ``tuck_full``.
5. **behind**: how far the fingertip lies back toward the wrist from the thumb tip, along
   the hand's axis (wrist to middle knuckle), is 1 below ``behind_full`` and 0 above
   ``behind_zero``. It tells which part of the finger the thumb is on: in a pinch the thumb
   meets the fingertip, so the tip is level with the thumb tip or beyond it (-0.07 to 0.025,
   0.5-99.5 %, on the synthetic pinches and near-misses; -0.055 to 0.009 on the shared
   video's); a thumb resting on a folded finger's middle phalanx has that finger's tip curled
   in under it (the video's fists: 0.12-0.2). A tracker reads folded fingers less folded,
   which brings the tip back out toward the thumb; along the hand's axis most of the step
   stays (tracker-like counting poses that pass the distance, nearest and extension gates:
   median 0.06, 57 % at or above 0.05), where the wrist-distance difference used before read
   -0.04 to 0.03 on them (the uncurled tip moves partly across the palm). Unlike the
   extension alone it does not depend on how folded the tracker thinks the finger is, so the
   extension ramp can sit low enough to keep deep real pinches (fingers flexed to 0.6).

Looked at and left out (tracker-like synthetic poses against the shared video's pinches):
the curl of the *other* fingers (folded in counting "one" and in a pinch with the other
fingers tucked alike); the thumb's own flexion (0.7-1.0 both in pinches and resting on the
fingers); whether the fingertip or the middle phalanx is nearest the thumb tip (the tracker
puts the thumb tip of the video's real index pinches 1.7-3.8 times nearer the index's middle
phalanx than its tip); the direction of the finger's distal phalanx and how the thumb's
distal phalanx opposes it (the video's middle and ring pinches lie outside the synthetic
pinches' range, and the counting poses inside it). What still passes every gate is a
counting pose whose tracked fingertip lies 7-15 mm from the thumb tip and level with it: a
pinch by every measure above; stricter margins (0.05-0.075) or an earlier behind ramp
(0.02-0.045) would gain one point on count_one at half a point of curled pinches.

The retargeter turns an activation ``a`` into a thumb-to-fingertip term whose target is the
human vector shrunk by ``1 - a`` and whose weight grows with ``a``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, fields

import numpy as np

from dexhand.teleop.keypoints import (
    DIGIT_KEYPOINTS,
    MIDDLE_MCP,
    SIZE_PATH,
    THUMB_TIP,
    TIPS,
    WRIST,
    thumb_tip_distances,
)

PINCH_FINGERS = ("index", "middle", "ring")  # the pinky only competes (the robot lacks it)


@dataclass(frozen=True)
class PinchThresholds:
    """Ramp ends of the five gates (fractions; see the module docstring)."""

    close: float = 0.20
    open: float = 0.27
    nearest_full: float = 0.8
    nearest_zero: float = 1.0
    margin_zero: float = 0.04
    margin_full: float = 0.07
    tuck_zero: float = 0.52
    tuck_full: float = 0.60
    behind_full: float = 0.025
    behind_zero: float = 0.05

    def validate(self, source: str = "pinch thresholds") -> None:
        pairs = {
            "close < open": self.close < self.open,
            "nearest_full < nearest_zero": self.nearest_full < self.nearest_zero,
            "margin_zero < margin_full": self.margin_zero < self.margin_full,
            "tuck_zero < tuck_full": self.tuck_zero < self.tuck_full,
            "behind_full < behind_zero": self.behind_full < self.behind_zero,
        }
        bad = [k for k, ok in pairs.items() if not ok]
        finite = all(math.isfinite(getattr(self, f.name)) for f in fields(self))
        if bad or not finite or min(self.close, self.nearest_full, self.tuck_zero) <= 0:
            raise ValueError(
                f"{source}: need finite thresholds, close, nearest_full and tuck_zero > 0, "
                f"and {', '.join(pairs)}" + (f" (not: {', '.join(bad)})" if bad else "")
            )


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


def behind(kp: np.ndarray | list, finger: str, size: float | None = None) -> float:
    """How far the fingertip lies back from the thumb tip along the hand's axis (wrist to
    middle knuckle), over the hand size: > 0 when the fingertip is curled in past the thumb
    tip (the thumb on the finger, not on its tip). Any rigid frame (the axis comes from the
    keypoints)."""
    pts = kp.tolist() if isinstance(kp, np.ndarray) else kp
    size = hand_size(pts) if size is None else size
    wx, wy, wz = pts[WRIST]
    mx, my, mz = pts[MIDDLE_MCP]
    ax, ay, az = mx - wx, my - wy, mz - wz
    (tx, ty, tz), (fx, fy, fz) = pts[THUMB_TIP], pts[TIPS[finger]]
    along = (tx - fx) * ax + (ty - fy) * ay + (tz - fz) * az
    return along / max(math.sqrt(ax * ax + ay * ay + az * az) * size, 1e-12)


def thumb_distances(kp: np.ndarray | list, size: float | None = None) -> dict[str, float]:
    """Thumb-tip-to-fingertip distances over the hand size, for all four fingers."""
    pts = kp.tolist() if isinstance(kp, np.ndarray) else kp
    size = hand_size(pts) if size is None else size
    scale = 1.0 / max(size, 1e-9)
    return {f: d * scale for f, d in thumb_tip_distances(pts).items()}


def pinch_gates(
    kp: np.ndarray | list, finger: str, thresholds: PinchThresholds, size: float | None = None
) -> dict[str, float]:
    """The five gate values of one finger (all computed; for explaining a frame)."""
    th = thresholds
    pts = kp.tolist() if isinstance(kp, np.ndarray) else kp
    size = hand_size(pts) if size is None else size
    dist = thumb_distances(pts, size)
    other = min(d for g, d in dist.items() if g != finger)
    d = dist[finger]
    return {
        "distance": _ramp_down(d, th.close, th.open),
        "nearest": _ramp_down(d / max(other, 1e-9), th.nearest_full, th.nearest_zero),
        "margin": 1.0 - _ramp_down(other - d, th.margin_zero, th.margin_full),
        "extension": 1.0 - _ramp_down(extension(pts, finger), th.tuck_zero, th.tuck_full),
        "behind": _ramp_down(behind(pts, finger, size), th.behind_full, th.behind_zero),
    }


def pinch_activations(
    kp: np.ndarray | list, thresholds: PinchThresholds, size: float | None = None
) -> dict[str, float]:
    """Activation in [0, 1] of a thumb pinch on index, middle and ring (MediaPipe (21, 3)).

    The product of :func:`pinch_gates`, stopping at the first zero (the per-frame path).
    ``size``: the human hand size (m), by default this frame's :func:`hand_size`.
    """
    th = thresholds
    pts = kp.tolist() if isinstance(kp, np.ndarray) else kp
    size = hand_size(pts) if size is None else size
    dist = thumb_distances(pts, size)
    out = {}
    for f in PINCH_FINGERS:
        d = dist[f]
        a = _ramp_down(d, th.close, th.open)
        if a > 0.0:
            other = min(x for g, x in dist.items() if g != f)
            a *= _ramp_down(d / max(other, 1e-9), th.nearest_full, th.nearest_zero)
            a *= 1.0 - _ramp_down(other - d, th.margin_zero, th.margin_full)
        if a > 0.0:
            a *= _ramp_down(behind(pts, f, size), th.behind_full, th.behind_zero)
        if a > 0.0:
            a *= 1.0 - _ramp_down(extension(pts, f), th.tuck_zero, th.tuck_full)
        out[f] = a
    return out
