"""The synthetic hand's pinch confusers and near-misses, with the pinch a person calls each.

Why they exist: the paper's gestures (``synthetic_hand.GESTURES``) never put the thumb on a
curled finger, so a pinch detector could pass them and still pinch whenever a person counts
"one" with the thumb on the folded fingers. Each handshape here is built on one
:class:`~dexhand.people.synthetic_hand.SyntheticHand` (its sampled size and segment lengths)
with the same kind of seeded joint variation as its gestures, from a stream of its own (so
the gestures and sequences of a hand do not change). ``PINCH_LABEL`` in synthetic_hand is
the label:

- ``count_one``: index straight, the other fingers folded, the thumb tip pressed on the
  middle phalanx of the folded middle or ring finger. No pinch.
- ``count_two``: index and middle straight (a V), ring and pinky folded, the thumb tip on
  the ring finger's middle phalanx. No pinch.
- ``fist_thumb_over``: a fist with the thumb laid over the fingers, its tip on the middle
  phalanges between the middle and the ring finger. No pinch.
- ``loose_o``: every finger curved as around a ball, the thumb tip opposite the gap between
  the index and middle tips (as far from either, within 3 % of their spacing), 20-35 mm from
  it, the ring and pinky tips 15 % further: an "O" that is not closed, a grasp shape with no
  one finger meeting the thumb. No pinch.
- ``near_miss_<finger>``: the pinch gesture with the tips 5-15 mm apart (drawn; the thumb's
  solve lands within about 1 mm of it). Labelled as that
  finger's pinch: the person means it, and 5-15 mm is well inside what a tracked contact
  measures (20-40 mm thumb-to-fingertip on the shared video's real pinches).
- ``pinch_<finger>_curled``: a real pinch with the fingers not involved folded (the index
  and, for the ring, the middle finger straight, as in counting): the pinch that looks most
  like ``count_one``/``count_two`` except that the thumb meets the fingertip.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
from scipy.optimize import least_squares

from dexhand.people import hand_model as hm
from dexhand.teleop.keypoints import thumb_tip_distances


class PosedHand(Protocol):
    """What a handshape needs of the hand it poses (a :class:`SyntheticHand`), named here so
    that this module, which the synthetic hand calls, does not import it back."""

    seed: int
    shape: hm.HandShape
    pinch_gap: float

    def _vary(
        self, base: np.ndarray, deg: float = 4.0, rng: np.random.Generator | None = None
    ) -> np.ndarray: ...

    def _thumb_ik(
        self, target: np.ndarray | None, finger: str | None, fingers: dict[str, np.ndarray],
        gap: float | None = None,
    ) -> tuple[np.ndarray, float]: ...  # fmt: skip

    def angles(self, gesture: str) -> hm.HandAngles: ...

    def keypoints(self, gesture: str | hm.HandAngles) -> np.ndarray: ...


# A finger folded into the palm while counting: each hand folds between loosely and tightly
# (drawn once per handshape), then every finger varies about that like the gestures do.
_FOLD_LOOSE, _FOLD_TIGHT = hm._curl(50, 60, 25), hm._curl(85, 100, 60)
_FIST = hm._curl(85, 100, 60)
_O_CURL = {"index": hm._curl(40, 55, 30), "middle": hm._curl(45, 55, 30),
           "ring": hm._curl(50, 55, 30), "pinky": hm._curl(55, 55, 30)}  # fmt: skip
_DEEP_PINCH = {"index": hm._curl(55, 55, 30, 3), "middle": hm._curl(55, 55, 30, 4),
               "ring": hm._curl(60, 60, 30, 8)}  # fmt: skip
REACH_M = 0.004  # the thumb tip must end this close to its resting target
# Resting across the fingers the thumb adducts further than in any pinch (the ring finger's
# middle phalanx is out of reach at the gestures' -45 deg CMC abduction bound).
_REST_LO = hm._THUMB_LO.copy()
_REST_LO[0] = np.radians(-75.0)


def phalanx_surface(
    hand: PosedHand, finger: str, a: np.ndarray, t: float, depth: float
) -> np.ndarray:
    """A point on the back of a finger's middle phalanx: fraction ``t`` from PIP to DIP,
    ``depth`` (m) out along the dorsal normal (keypoints are joint centres: finger and thumb
    each about 7-8 mm thick)."""
    pts = hm.finger_points(hand.shape, finger, a)
    rot = (
        hm._rx(-(hm._SPLAY[finger] + a[1])) @ hm._ry(a[0]) @ hm._ry(a[2])
    )  # the middle phalanx's frame
    return pts[1] + t * (pts[2] - pts[1]) - depth * rot[:, 0]  # flexion turns toward +x


def _fold(rng: np.random.Generator) -> np.ndarray:
    s = rng.uniform(0.0, 1.0)
    return (1 - s) * _FOLD_LOOSE + s * _FOLD_TIGHT


def _rest_thumb(
    hand: PosedHand,
    fingers: dict[str, np.ndarray],
    surface: Callable[[float], np.ndarray],
    u0: float,
    name: str,
) -> hm.HandAngles:
    """Thumb angles putting its tip on ``surface(u)``, ``u`` in [0, 1] free but kept near the
    drawn ``u0`` (a resting thumb slides to where it reaches)."""

    def residual(x: np.ndarray) -> np.ndarray:
        tip = hm.thumb_points(hand.shape, x[:4])[3]
        reg = np.r_[0.003 * (x[:4] - hm._THUMB_NATURAL), 0.02 * (x[4] - u0)]
        return np.r_[(tip - surface(x[4])) / hand.shape.scale, reg]

    x0 = np.r_[hm._THUMB_NATURAL, u0]
    sol = least_squares(residual, x0, bounds=(np.r_[_REST_LO, 0.0], np.r_[hm._THUMB_HI, 1.0]))
    thumb = sol.x[:4]
    miss = float(np.linalg.norm(hm.thumb_points(hand.shape, thumb)[3] - surface(sol.x[4])))
    if miss > REACH_M:
        raise RuntimeError(f"seed {hand.seed}: {name}: the thumb misses its rest by {miss:.4f} m")
    return hm.HandAngles(fingers, thumb)


def _counting(
    hand: PosedHand, rng: np.random.Generator, straight: tuple[str, ...], name: str
) -> hm.HandAngles:
    """Fingers in ``straight`` held up, the rest folded, the thumb on a folded middle phalanx."""
    return _redrawn(lambda: _counting_once(hand, rng, straight, name))


def _redrawn(build: Callable[[], hm.HandAngles], tries: int = 8) -> hm.HandAngles:
    """``build()`` again with fresh draws while the thumb cannot reach its rest (a hand whose
    thumb is too short for that fold or opening), up to ``tries`` times, then its error."""
    for _ in range(tries - 1):
        try:
            return build()
        except RuntimeError:
            pass
    return build()


def _counting_once(
    hand: PosedHand, rng: np.random.Generator, straight: tuple[str, ...], name: str
) -> hm.HandAngles:
    fold = _fold(rng)
    fingers = {f: hand._vary(fold, 4.0, rng) for f in ("index", "middle", "ring", "pinky")}
    for i, f in enumerate(straight):
        spread = np.radians([0.0, rng.uniform(0.0, 8.0) * (1 - 2 * i), 0.0, 0.0])
        fingers[f] = np.maximum(hand._vary(hm._OPEN, 2.0, rng), np.radians([0, -10, 0, 0])) + spread
    folded = [f for f in ("middle", "ring") if f not in straight]
    under = folded[int(rng.integers(len(folded)))]
    depth = rng.uniform(0.012, 0.016) * hand.shape.scale
    side = np.array([0.0, rng.uniform(-0.003, 0.003), 0.0])

    def surface(u: float) -> np.ndarray:
        return phalanx_surface(hand, under, fingers[under], 0.15 + 0.8 * u, depth) + side

    return _rest_thumb(hand, fingers, surface, rng.uniform(0.1, 0.9), name)


def _fist_thumb_over(hand: PosedHand, rng: np.random.Generator) -> hm.HandAngles:
    fingers = {f: hand._vary(_FIST, 4.0, rng) for f in ("index", "middle", "ring", "pinky")}
    t, depth = rng.uniform(0.3, 0.7), rng.uniform(0.012, 0.016) * hand.shape.scale
    mid = phalanx_surface(hand, "middle", fingers["middle"], t, depth)
    ring = phalanx_surface(hand, "ring", fingers["ring"], t, depth)

    def surface(u: float) -> np.ndarray:  # from the middle finger's phalanx to the ring's
        return mid + (0.4 + 0.6 * u) * (ring - mid)

    return _rest_thumb(hand, fingers, surface, rng.uniform(0.0, 1.0), "fist_thumb_over")


def _loose_o(hand: PosedHand, rng: np.random.Generator) -> hm.HandAngles:
    fingers = {f: hand._vary(c, 4.0, rng) for f, c in _O_CURL.items()}
    tips = {f: hm.finger_points(hand.shape, f, fingers[f])[3] for f in ("index", "middle")}
    across = tips["index"] - tips["middle"]
    centre = 0.5 * (tips["index"] + tips["middle"]) + rng.uniform(-0.03, 0.03) * across
    thumb0 = hm.thumb_points(hand.shape, np.radians([45.0, 40.0, 20.0, 15.0]))[3]
    away = thumb0 - centre
    away -= away.dot(across) / across.dot(across) * across  # as far from either tip
    away /= np.linalg.norm(away)
    side = np.cross(across, away) / np.linalg.norm(across)
    gap = rng.uniform(0.020, 0.035) * hand.shape.scale

    def surface(u: float) -> np.ndarray:  # on the circle as far from either tip, gap held
        turn = 0.5 * np.pi * (u - 0.5)
        return centre + gap * (np.cos(turn) * away + np.sin(turn) * side)

    angles = _rest_thumb(hand, fingers, surface, 0.5, "loose_o")
    d = thumb_tip_distances(hm.hand_points(hand.shape, angles))
    if min(d["ring"], d["pinky"]) < 1.15 * max(d["index"], d["middle"]):
        raise RuntimeError(f"seed {hand.seed}: loose_o: the thumb turned to the ring or pinky")
    return angles


def _pinch(
    hand: PosedHand, rng: np.random.Generator, finger: str, gap: float, curled: bool
) -> hm.HandAngles:
    """The thumb ``gap`` (m) from ``finger``'s tip; the others relaxed, or folded if ``curled``
    (then the index, and for a ring pinch the middle finger too, stays straight)."""
    if curled:
        up = {"index": (), "middle": ("index",), "ring": ("index", "middle")}[finger]
        fold = _fold(rng)
        fingers = {f: hand._vary(fold, 4.0, rng) for f in ("index", "middle", "ring", "pinky")}
        fingers |= {f: hand._vary(hm._OPEN, 2.0, rng) for f in up}
        fingers[finger] = hand._vary(_DEEP_PINCH[finger], 4.0, rng)
    else:
        fingers = {
            f: hand._vary(hm._RELAXED, 4.0, rng) for f in ("index", "middle", "ring", "pinky")
        }
        if finger == "ring":
            fingers["pinky"] = hand._vary(hm._curl(40, 40, 20), 4.0, rng)
        fingers[finger] = hand._vary(hm._PINCH_CURL[finger], 3.0, rng)
    thumb, curl = hand._thumb_ik(None, finger, fingers, gap)
    fingers[finger] = fingers[finger] * np.array([curl, 1.0, curl, curl])
    return hm.HandAngles(fingers, thumb)


def solve_handshape(hand: PosedHand, name: str, rng: np.random.Generator) -> hm.HandAngles:
    """Joint angles of handshape ``name`` (one of ``synthetic_hand.HANDSHAPES``) on ``hand``."""
    if name == "count_one":
        return _counting(hand, rng, ("index",), name)
    if name == "count_two":
        return _counting(hand, rng, ("index", "middle"), name)
    if name == "fist_thumb_over":
        return _fist_thumb_over(hand, rng)
    if name == "loose_o":
        return _redrawn(lambda: _loose_o(hand, rng))
    for finger in ("index", "middle", "ring"):
        if name == f"near_miss_{finger}":
            return _pinch(hand, rng, finger, rng.uniform(0.005, 0.015), curled=False)
        if name == f"pinch_{finger}_curled":
            return _pinch(hand, rng, finger, hand.pinch_gap, curled=True)
    raise ValueError(f"unknown handshape {name!r}")


def tracked_keypoints(
    hand: PosedHand,
    gesture: str,
    rng: np.random.Generator,
    noise_m: float = 0.002,
    uncurl: tuple[float, float] = (0.7, 1.0),
) -> np.ndarray:
    """(21, 3) palm-frame keypoints of ``gesture`` as a hand tracker reports them: the folded
    fingers less folded (their flexion times one factor drawn from ``uncurl``; the thumb where
    it was) and Gaussian noise of ``noise_m`` (m) on every coordinate.

    Why: MediaPipe regresses folded, partly hidden fingers toward a relaxed hand. On the
    shared video its fists read 0.45-0.57 fingertip-to-wrist over finger length where this
    hand's fists are 0.33-0.41, about the difference a 0.7-0.8 flexion factor makes; a
    detector that only holds on exact folds would not hold on tracked ones.
    """
    angles = hand.angles(gesture)
    k = rng.uniform(*uncurl)
    fingers = {
        f: a * np.array([k, 1.0, k, k]) if a[0] + a[2] > np.radians(120.0) else a
        for f, a in angles.fingers.items()
    }
    kp = hand.keypoints(hm.HandAngles(fingers, angles.thumb))
    return kp + rng.normal(0.0, noise_m, kp.shape) if noise_m > 0 else kp
