"""Human pinch detection for the retargeter: how strongly the thumb pinches each finger.

A pinch is a graded *activation* in [0, 1] per finger (index, middle, ring), from this frame's
geometry only (no state, so no hysteresis can keep a pinch after the release, and no lag).
Every length is a fraction of the hand size (wrist to middle fingertip through the joints),
so a child's hand and an adult's read alike. For finger ``f``, with ``d_g`` the
thumb-tip-to-fingertip distance of finger ``g`` and ``other`` the nearest other tip's (the
pinky included, which the robot lacks), the activation is the product of three gates:

1. **distance**: ``d_f`` is 1 below ``close`` and 0 above ``open`` (the approach: this is what
   makes the activation grow as the thumb comes in).
2. **nearest**: ``d_f / other`` is 1 below ``nearest_full``, 0 above ``nearest_zero``: the
   thumb is on this finger's tip rather than another's. ``nearest_zero`` is 1.15, past 1:
   in real ring pinches the little fingertip, curled along, is often as near the thumb as the
   ring's (the shape score tells them apart; 1.0 cost 1 of 107 ASL 7 photos).
3. **shape**: how the hand is shaped around the contact, a logit from a small network
   (:mod:`dexhand.teleop.pinch_model`: one tanh layer of 16 units) ramped from 0 at
   ``shape_zero`` to 1 at ``shape_full``. Its inputs, for finger ``f``:

   - ``margin = other - d_f``: how clearly the other tips stand off. In a pinch they are a
     step further; a thumb resting on curled fingers is near several tips at once.
   - ``reach = |tip - MCP| / (finger length from the MCP)``: how far the finger reaches out
     from its knuckle, 1 straight. A pinching finger reaches out to meet the thumb; a finger
     the thumb rests on is curled into the palm, its tip back near its knuckle.
   - ``rival_reach``: the reach of the finger whose tip is the next nearest the thumb (the
     ``other`` of the margin). Where the margin is small because a straight finger stands
     beside the pinch (ASL 8: the index up beside the middle pinch) it is near 1; where the
     thumb lies on a cluster of curled fingers it is low.
   - ``behind``: how far the fingertip lies back toward the wrist from the thumb tip along the
     hand's axis (wrist to middle knuckle).
   - ``extension``: the fingertip's distance to the wrist over the finger's length.
   - the palm-frame positions (x out of the palm, y toward the thumb, z toward the fingers;
     :mod:`dexhand.teleop.palm_frame`) of the finger's PIP, DIP and tip, the thumb's IP
     joint and the little fingertip, relative to the thumb tip, over the hand size;
   - which finger is asked about (``is_middle``, ``is_ring``).

Where the numbers come from: real people's hands, tracked. The ASL digit photos of
``../shared/data/asl_dev`` (about 105 per handshape; :mod:`dexhand.teleop.asl_photos`), each
held for a few frames and tracked by MediaPipe, give the pinches (ASL 9, 8, 7: index, middle,
ring) against the thumb resting on curled fingers (ASL 1, 2, 3), the thumb on the little
finger (6) and open hands (4, 5); the network is fitted on them, with the synthetic
handshapes as extra data (``scripts/fit_pinch_model.py``, which prints its cross-validation
by photo: 100 / 98.1 / 98.1 % right on ASL 9 / 8 / 7, 99.1-100 % no pinch on 1, 2, 3, 6).
The inputs that carry the decision (mean |share| of the logit, :func:`explain`, on the
photos' last frames that pass the distance and nearest gates) are ``margin`` (0.51 on the
pinches, 0.45 on ASL 1, 0.70 on ASL 2), ``tip_x`` (0.46 / 0.30 / 0.24: in a pinch the
fingertip sits in front of the thumb tip, out of the palm; a resting thumb lies over the
fingertip), ``reach`` (0.25 / 0.61 / 0.26) and ``pinky_tip_z`` (0.24 / 0.27 / 0.27); the
real ranges there (5-95 %):

| input | real pinches | thumb on curled middle (ASL 1) | on curled ring (ASL 2) |
|---|---|---|---|
| margin | 0.11 to 0.38 | 0.00 to 0.17 | 0.00 to 0.10 |
| reach | 0.68 to 0.87 | 0.40 to 0.66 | 0.56 to 0.76 |
| rival_reach | 0.93 to 0.99 | 0.46 to 0.94 | 0.56 to 0.83 |
| behind | -0.09 to 0.08 | -0.03 to 0.19 | -0.02 to 0.22 |
| tip_x | -0.03 to 0.14 | -0.12 to 0.01 | -0.09 to 0.03 |
| pinky_tip_z | 0.06 to 0.23 | -0.30 to -0.05 | -0.27 to -0.04 |

``behind``, the gate that cut a quarter of real ring pinches when it was a hard ramp (on real
tracked pinches the fingertip often lies back from the thumb tip: 26 % of the photos' pinches
at 0.025 or more, where that ramp began to close), moves the logit little (|share| about
0.03). ``pinky_tip_z`` is where the photos' pinches differ from the resting thumbs (ASL 9-7
hold the little finger up, ASL 1-2 curl it); the synthetic pinches with the other fingers
tucked (``pinch_<finger>_curled``) keep a pinch from needing it: their shape gate is above
0.5 on every drawn hand, above 0.9 on 90 % (the middle one is the weakest).

Looked at and left out: a logistic regression on the first five inputs alone (the score
before this network: 100 / 97.2 / 95.3 % on ASL 9 / 8 / 7 through the retargeter); the same
network without the little fingertip (ASL 7 96.2 %, ASL 2 91.5 %); the synthetic curled
pinches weighted 3x (ASL 7 95.3 %); per-finger biases on the linear score (no gain); a
softer or later shape ramp (0 to 2: ASL 7 89.6 %); the log of ``other / d_f``; the thumb
tip's distance to the finger's DIP or PIP; the little finger's reach. Tracking each frame and
its mirror image and averaging the two hands: on the shared video the mirror view draws the
thumb tip toward the index in the middle pinch, whose labelled frames then close in 33 %
instead of 95 %: not taken.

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
from dexhand.teleop.palm_frame import to_palm
from dexhand.teleop.pinch_model import (
    DEFAULT_MODEL,
    GEOMETRY_POINTS,
    ShapeModel,
    load_shape_model,
)

PINCH_FINGERS = ("index", "middle", "ring")  # the pinky only competes (the robot lacks it)
# the shape score's inputs
SHAPE_FEATURES = ("margin", "reach", "rival_reach", "behind", "extension")


@dataclass(frozen=True)
class PinchThresholds:
    """Ramp ends of the distance and nearest gates, the shape model and its ramp (module
    docstring). ``shape_model``: :func:`~dexhand.teleop.pinch_model.load_shape_model`'s name."""

    close: float = 0.20
    open: float = 0.27
    nearest_full: float = 0.8
    nearest_zero: float = 1.15
    shape_model: str = DEFAULT_MODEL
    shape_zero: float = -1.0
    shape_full: float = 1.0

    def validate(self, source: str = "pinch thresholds") -> None:
        pairs = {
            "close < open": self.close < self.open,
            "nearest_full < nearest_zero": self.nearest_full < self.nearest_zero,
            "shape_zero < shape_full": self.shape_zero < self.shape_full,
        }
        bad = [k for k, ok in pairs.items() if not ok]
        numbers = [getattr(self, f.name) for f in fields(self) if f.name != "shape_model"]
        finite = all(math.isfinite(v) for v in numbers)
        if bad or not finite or min(self.close, self.nearest_full) <= 0:
            raise ValueError(
                f"{source}: need finite thresholds, close and nearest_full > 0, "
                f"and {', '.join(pairs)}" + (f" (not: {', '.join(bad)})" if bad else "")
            )
        load_shape_model(self.shape_model)  # a missing or bad file is named now, not mid-loop

    def model(self) -> ShapeModel:
        return load_shape_model(self.shape_model)

    def shape_logit(self, features: dict[str, float]) -> float:
        """The shape score (logit) of one finger's :func:`shape_features`."""
        model = self.model()
        return model.logit([features[n] for n in model.inputs])

    def shape_gate(self, logit: float) -> float:
        return 1.0 - _ramp_down(logit, self.shape_zero, self.shape_full)


def _ramp_down(x: float, full: float, zero: float) -> float:
    """1 at or below ``full``, 0 at or above ``zero``, smoothstep in between."""
    s = min(1.0, max(0.0, (zero - x) / (zero - full)))
    return s * s * (3.0 - 2.0 * s)


def _points(kp: np.ndarray | list) -> list:
    return kp.tolist() if isinstance(kp, np.ndarray) else kp


def hand_size(kp: np.ndarray | list) -> float:
    """Length (m) of the wrist -> middle fingertip path through the joints."""
    pts = _points(kp)
    return sum(math.dist(pts[a], pts[b]) for a, b in itertools.pairwise(SIZE_PATH))


def extension(kp: np.ndarray | list, finger: str) -> float:
    """Fingertip-to-wrist distance over the finger's joint-path length from the wrist."""
    pts = _points(kp)
    path = (WRIST, *DIGIT_KEYPOINTS[finger])
    length = sum(math.dist(pts[a], pts[b]) for a, b in itertools.pairwise(path))
    return math.dist(pts[path[-1]], pts[WRIST]) / max(length, 1e-9)


def reach(kp: np.ndarray | list, finger: str) -> float:
    """Fingertip-to-MCP distance over the finger's joint-path length from its MCP (1 when
    straight; small when the finger is curled into the palm)."""
    pts = _points(kp)
    path = DIGIT_KEYPOINTS[finger]
    length = sum(math.dist(pts[a], pts[b]) for a, b in itertools.pairwise(path))
    return math.dist(pts[path[-1]], pts[path[0]]) / max(length, 1e-9)


def behind(kp: np.ndarray | list, finger: str, size: float | None = None) -> float:
    """How far the fingertip lies back from the thumb tip along the hand's axis (wrist to
    middle knuckle), over the hand size: > 0 when the fingertip is curled in past the thumb
    tip (the thumb on the finger, not on its tip). Any rigid frame (the axis comes from the
    keypoints)."""
    pts = _points(kp)
    size = hand_size(pts) if size is None else size
    wx, wy, wz = pts[WRIST]
    mx, my, mz = pts[MIDDLE_MCP]
    ax, ay, az = mx - wx, my - wy, mz - wz
    (tx, ty, tz), (fx, fy, fz) = pts[THUMB_TIP], pts[TIPS[finger]]
    along = (tx - fx) * ax + (ty - fy) * ay + (tz - fz) * az
    return along / max(math.sqrt(ax * ax + ay * ay + az * az) * size, 1e-12)


def thumb_distances(kp: np.ndarray | list, size: float | None = None) -> dict[str, float]:
    """Thumb-tip-to-fingertip distances over the hand size, for all four fingers."""
    pts = _points(kp)
    size = hand_size(pts) if size is None else size
    scale = 1.0 / max(size, 1e-9)
    return {f: d * scale for f, d in thumb_tip_distances(pts).items()}


# Per pinch finger, the keypoints of pinch_model.GEOMETRY_POINTS in their order: the finger's
# PIP, DIP and tip, the thumb's IP, the little fingertip.
_GEOMETRY_IDS = {
    f: [*DIGIT_KEYPOINTS[f][1:], DIGIT_KEYPOINTS["thumb"][2], TIPS["pinky"]] for f in PINCH_FINGERS
}
_GEOMETRY_NAMES = [f"{p}_{a}" for p in GEOMETRY_POINTS for a in "xyz"]


def _geometry(pts: list, finger: str, size: float) -> dict[str, float]:
    """Palm-frame positions of ``_GEOMETRY_IDS[finger]`` relative to the thumb tip, over the
    hand size, named as the shape model's inputs."""
    palm = to_palm(np.asarray(pts, float), "right", 1.0 / max(size, 1e-12))
    xyz = (palm[_GEOMETRY_IDS[finger]] - palm[THUMB_TIP]).ravel().tolist()
    return dict(zip(_GEOMETRY_NAMES, xyz, strict=True))


def shape_features(
    kp: np.ndarray | list, finger: str, size: float | None = None,
    dist: dict[str, float] | None = None,
) -> dict[str, float]:  # fmt: skip
    """The shape model's inputs for one finger (``pinch_model.INPUTS``; the hand-shape ones
    are :data:`SHAPE_FEATURES`)."""
    pts = _points(kp)
    size = hand_size(pts) if size is None else size
    dist = thumb_distances(pts, size) if dist is None else dist
    rival = min((g for g in dist if g != finger), key=dist.__getitem__)
    return {
        "margin": dist[rival] - dist[finger],
        "reach": reach(pts, finger),
        "rival_reach": reach(pts, rival),
        "behind": behind(pts, finger, size),
        "extension": extension(pts, finger),
        **_geometry(pts, finger, size),
        "is_middle": float(finger == "middle"),
        "is_ring": float(finger == "ring"),
    }


def contact_gates(
    kp: np.ndarray | list, finger: str, thresholds: PinchThresholds, size: float | None = None
) -> dict[str, float]:
    """The distance and nearest gate of one finger: is the thumb tip on this fingertip?"""
    th = thresholds
    pts = _points(kp)
    size = hand_size(pts) if size is None else size
    dist = thumb_distances(pts, size)
    other = min(d for g, d in dist.items() if g != finger)
    d = dist[finger]
    return {
        "distance": _ramp_down(d, th.close, th.open),
        "nearest": _ramp_down(d / max(other, 1e-9), th.nearest_full, th.nearest_zero),
    }


def pinch_gates(
    kp: np.ndarray | list, finger: str, thresholds: PinchThresholds, size: float | None = None
) -> dict[str, float]:
    """The three gate values of one finger (all computed; for explaining a frame)."""
    pts = _points(kp)
    size = hand_size(pts) if size is None else size
    shape = thresholds.shape_logit(shape_features(pts, finger, size))
    return contact_gates(pts, finger, thresholds, size) | {"shape": thresholds.shape_gate(shape)}


def explain(
    kp: np.ndarray | list, finger: str, thresholds: PinchThresholds, size: float | None = None
) -> dict[str, float]:
    """Each input's value and how much it moved the shape logit (``<input>_share``: the logit
    minus the logit with that input at its training mean), the logit and the gates: why a
    frame pinches ``finger`` or not."""
    th = thresholds
    feats = shape_features(kp, finger, size)
    model = th.model()
    x = [feats[n] for n in model.inputs]
    out: dict[str, float] = dict(feats)
    out.update({f"{n}_share": v for n, v in model.shares(x).items()})
    out["shape_logit"] = model.logit(x)
    return out | pinch_gates(kp, finger, th, size)


def pinch_activations(
    kp: np.ndarray | list, thresholds: PinchThresholds, size: float | None = None
) -> dict[str, float]:
    """Activation in [0, 1] of a thumb pinch on index, middle and ring (MediaPipe (21, 3)).

    The product of :func:`pinch_gates`, stopping at the first zero (the per-frame path).
    ``size``: the human hand size (m), by default this frame's :func:`hand_size`.
    """
    th = thresholds
    pts = _points(kp)
    size = hand_size(pts) if size is None else size
    dist = thumb_distances(pts, size)
    out = {}
    for f in PINCH_FINGERS:
        d = dist[f]
        a = _ramp_down(d, th.close, th.open)
        if a > 0.0:
            other = min(x for g, x in dist.items() if g != f)
            a *= _ramp_down(d / max(other, 1e-9), th.nearest_full, th.nearest_zero)
        if a > 0.0:
            a *= th.shape_gate(th.shape_logit(shape_features(pts, f, size, dist)))
        out[f] = a
    return out
