"""A parametric human hand that performs the paper's gestures, as 21 MediaPipe keypoints.

Public API (stable; the retargeter, teleoperator, demo and tests rely on it):

- ``GESTURES``: ``("open", "fist", "pinch_index", "pinch_middle", "pinch_ring")``;
  ``PINCH_FINGER`` maps each pinch gesture to the finger the thumb touches; ``TRANSITION`` is the
  label of frames between two held gestures.
- ``HANDSHAPES``: the pinch confusers and near-misses of
  :mod:`~dexhand.people.synthetic_handshapes` (thumb on curled fingers counting "one"/"two", a
  fist with the thumb over the fingers, a loose "O", near-miss and curled-finger pinches);
  ``PINCH_LABEL`` maps every gesture and handshape to the pinch a person would call it (a
  finger, or None). They are not in the default :meth:`SyntheticHand.schedule`.
- ``SyntheticHand(seed=0, hand="right", scale=None, pinch_gap=0.004)``: one human hand with
  seeded, human-like size and pose variation.
  ``.keypoints(gesture) -> (21, 3)`` (any gesture or handshape) metres in the hand's own
  palm frame (origin at the wrist, +z toward the middle MCP, +y toward the thumb for a right
  hand, +x out of the palm; a left hand is the mirror image), ``.sequence(...) ->
  SyntheticSequence`` (keypoints in a camera frame, per-frame ground-truth labels,
  timestamps and the rigid transform used).
- Streaming it as a hand-pose source (``make_source("synthetic")``, the demo's default) is
  :class:`~dexhand.people.synthetic_source.SyntheticSource`'s job.

Geometry is real: in a pinch the thumb tip is ``pinch_gap`` (default 4 mm) from the target
fingertip, found by a small inverse-kinematics solve of the thumb and the target finger's curl;
in the open hand every thumb-to-fingertip distance is > 5 cm (checked at construction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from dexhand.people.hand_model import (  # noqa: F401 (HandAngles, HandShape, hand_points: re-exported)
    _FIST,
    _OPEN,
    _PINCH_CURL,
    _RELAXED,
    _SPLAY,
    _THUMB_HI,
    _THUMB_LO,
    _THUMB_NATURAL,
    HandAngles,
    HandShape,
    _curl,
    finger_points,
    hand_points,
    thumb_points,
)
from dexhand.teleop.hand_pose import check_hand
from dexhand.teleop.keypoints import FINGERS, thumb_tip_distances

GESTURES: tuple[str, ...] = ("open", "fist", "pinch_index", "pinch_middle", "pinch_ring")
PINCH_FINGER: dict[str, str] = {
    "pinch_index": "index",
    "pinch_middle": "middle",
    "pinch_ring": "ring",
}
TRANSITION = "transition"
HANDSHAPES: tuple[str, ...] = (
    "count_one", "count_two", "fist_thumb_over", "loose_o",
    "near_miss_index", "near_miss_middle", "near_miss_ring",
    "pinch_index_curled", "pinch_middle_curled", "pinch_ring_curled",
)  # fmt: skip
PINCH_LABEL: dict[str, str | None] = {
    "open": None, "fist": None, **PINCH_FINGER,
    "count_one": None, "count_two": None, "fist_thumb_over": None, "loose_o": None,
    **{f"near_miss_{f}": f for f in PINCH_FINGER.values()},
    **{f"pinch_{f}_curled": f for f in PINCH_FINGER.values()},
}  # fmt: skip


@dataclass
class SyntheticSequence:
    """A rendered gesture sequence. ``keypoints`` (T, 21, 3) metres in the camera frame."""

    keypoints: np.ndarray
    labels: list[str]
    timestamps: np.ndarray
    camera_from_palm: np.ndarray  # (T, 4, 4); for a left hand the palm frame is mirrored

    def __len__(self) -> int:
        return len(self.labels)


class SyntheticHand:
    """A seeded human hand performing :data:`GESTURES`; see the module docstring."""

    def __init__(
        self,
        seed: int = 0,
        hand: str = "right",
        scale: float | None = None,
        pinch_gap: float = 0.004,
    ) -> None:
        self.seed = seed
        self.hand = check_hand(hand)
        self.pinch_gap = pinch_gap
        self.rng = np.random.default_rng(seed)
        self.shape = HandShape.sample(self.rng, scale)
        self._angles = {g: self._solve_gesture(g) for g in GESTURES}
        self._check()

    # -- poses ------------------------------------------------------------------------------
    def _vary(
        self, base: np.ndarray, deg: float = 4.0, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        rng = self.rng if rng is None else rng
        return base + np.radians(rng.normal(0.0, deg, size=4)) * np.array([1, 0.3, 1, 1])

    def _solve_gesture(self, gesture: str) -> HandAngles:
        if gesture == "open":
            fingers = {f: self._vary(_OPEN, 2.0) for f in FINGERS}
            fingers = {f: np.maximum(a, np.radians([0, -10, 0, 0])) for f, a in fingers.items()}
            thumb = np.radians([-10.0, -5.0, 5.0, 5.0]) + np.radians(self.rng.normal(0, 2, 4))
            return HandAngles(fingers, thumb)
        if gesture == "fist":
            fingers = {f: self._vary(_FIST) for f in FINGERS}
            pts = finger_points(self.shape, "middle", fingers["middle"])
            # The thumb rests across the front of the middle finger's middle phalanx.
            target = 0.5 * (pts[1] + pts[2]) + np.array([0.014, 0.006, 0.0]) * self.shape.scale
            thumb, _ = self._thumb_ik(target, None, fingers)
            return HandAngles(fingers, thumb)
        if gesture not in PINCH_FINGER:
            raise ValueError(f"unknown gesture {gesture!r}; expected one of {GESTURES}")
        finger = PINCH_FINGER[gesture]
        fingers = {f: self._vary(_RELAXED) for f in FINGERS}
        if finger == "ring":
            fingers["pinky"] = self._vary(_curl(40, 40, 20))  # the pinky follows the ring
        fingers[finger] = self._vary(_PINCH_CURL[finger], 3.0)
        thumb, curl = self._thumb_ik(None, finger, fingers)
        fingers[finger] = fingers[finger] * np.array([curl, 1.0, curl, curl])
        return HandAngles(fingers, thumb)

    def _thumb_ik(
        self,
        target: np.ndarray | None,
        finger: str | None,
        fingers: dict[str, np.ndarray],
        gap: float | None = None,
    ) -> tuple[np.ndarray, float]:
        """Thumb angles (and the target finger's curl factor) putting the thumb tip on target.

        With ``finger`` the target is that fingertip, approached to ``gap`` (default
        ``pinch_gap``) along the direction toward the thumb's IP; the finger's curl is free
        (scaled 0.6-1.6) too.
        """
        base = fingers[finger] if finger else None
        gap = self.pinch_gap if gap is None else gap

        def tip_target(x: np.ndarray) -> np.ndarray:
            if finger is None:
                return target
            pts = finger_points(self.shape, finger, base * np.array([x[4], 1.0, x[4], x[4]]))
            ip = thumb_points(self.shape, x[:4])[2]
            away = ip - pts[3]
            return pts[3] + gap * away / max(np.linalg.norm(away), 1e-9)

        def residual(x: np.ndarray) -> np.ndarray:
            tip = thumb_points(self.shape, x[:4])[3]
            reg = 0.01 * np.r_[x[:4] - _THUMB_NATURAL, 2.0 * (x[4] - 1.0)]
            return np.r_[(tip - tip_target(x)) / self.shape.scale, reg]

        x0 = np.r_[_THUMB_NATURAL, 1.0]
        lo, hi = np.r_[_THUMB_LO, 0.6], np.r_[_THUMB_HI, 1.6]
        sol = least_squares(residual, x0, bounds=(lo, hi), xtol=1e-10, ftol=1e-10)
        return sol.x[:4], float(sol.x[4]) if finger else 1.0

    def _check(self) -> None:
        """Fail loudly if a sampled hand cannot make the gestures geometrically."""
        for gesture, finger in PINCH_FINGER.items():
            d = thumb_tip_distances(self.keypoints(gesture))[finger]
            if d > 0.01:
                raise RuntimeError(f"seed {self.seed}: {gesture} leaves a {d * 1000:.1f} mm gap")
        open_d = min(thumb_tip_distances(self.keypoints("open")).values())
        if open_d < 0.05:
            raise RuntimeError(f"seed {self.seed}: open hand thumb within {open_d * 1000:.0f} mm")

    def angles(self, gesture: str) -> HandAngles:
        """Joint angles of a gesture or handshape (a handshape is built on first use, from its
        own seeded stream, so asking for one never changes this hand's gestures or sequences)."""
        if gesture not in self._angles:
            if gesture not in HANDSHAPES:
                raise ValueError(
                    f"unknown gesture {gesture!r}; expected one of {GESTURES + HANDSHAPES}"
                )
            from dexhand.people.synthetic_handshapes import solve_handshape

            rng = np.random.default_rng([self.seed, 13, HANDSHAPES.index(gesture)])
            self._angles[gesture] = solve_handshape(self, gesture, rng)
        return self._angles[gesture]

    def keypoints(self, gesture: str | HandAngles) -> np.ndarray:
        """(21, 3) keypoints (m) in this hand's palm frame (mirrored in y for a left hand)."""
        angles = self.angles(gesture) if isinstance(gesture, str) else gesture
        kp = hand_points(self.shape, angles)
        if self.hand == "left":
            kp[:, 1] *= -1.0
        return kp

    # -- sequences --------------------------------------------------------------------------
    def schedule(self, gestures: list[str] | None = None, cycles: int = 1) -> list[str]:
        """A gesture order: the given list, or ``cycles`` seeded shuffles of all gestures."""
        if gestures is not None:
            for g in gestures:
                self.angles(g)
            return list(gestures)
        order: list[str] = []
        for _ in range(cycles):
            perm = [GESTURES[i] for i in self.rng.permutation(len(GESTURES))]
            if order and perm[0] == order[-1]:
                perm.reverse()
            order += perm
        return order

    def sequence(
        self,
        gestures: list[str] | None = None,
        cycles: int = 1,
        fps: float = 30.0,
        hold_s: float = 1.0,
        transition_s: float = 0.5,
        camera: str = "random",
        motion: float = 0.0,
        noise_m: float = 0.0,
    ) -> SyntheticSequence:
        """Hold each gesture ``hold_s``, move smoothly to the next over ``transition_s``.

        ``camera``: ``"random"`` (a seeded random rigid camera pose) or ``"identity"`` (the
        palm frame). ``motion`` scales a slow rigid wobble of the whole hand (1.0: about
        15 deg and 4 cm), ``noise_m`` adds Gaussian keypoint noise (m).
        """
        order = self.schedule(gestures, cycles)
        n_hold, n_move = max(1, round(hold_s * fps)), max(0, round(transition_s * fps))
        frames: list[HandAngles] = []
        labels: list[str] = []
        for i, g in enumerate(order):
            if i > 0:
                prev = self.angles(order[i - 1])
                for k in range(1, n_move + 1):
                    s = k / (n_move + 1)
                    frames.append(prev.lerp(self.angles(g), s * s * (3 - 2 * s)))
                    labels.append(TRANSITION)
            frames += [self.angles(g)] * n_hold
            labels += [g] * n_hold
        local = np.array([self.keypoints(a) for a in frames])
        t = np.arange(len(frames)) / fps
        poses = self._camera_poses(t, camera, motion)
        kp = np.einsum("tij,tkj->tki", poses[:, :3, :3], local) + poses[:, None, :3, 3]
        if noise_m > 0:
            kp = kp + self.rng.normal(0.0, noise_m, kp.shape)
        if self.hand == "left":
            poses = poses @ np.diag([1.0, -1.0, 1.0, 1.0])
        return SyntheticSequence(kp, labels, t, poses)

    def _camera_poses(self, t: np.ndarray, camera: str, motion: float) -> np.ndarray:
        base = np.eye(4)
        if camera == "random":
            base[:3, :3] = Rotation.random(random_state=self.rng.integers(2**31)).as_matrix()
            base[:3, 3] = np.array([0.0, 0.0, 0.45]) + self.rng.normal(0, 0.05, 3)
        elif camera != "identity":
            raise ValueError(f"camera must be 'random' or 'identity', got {camera!r}")
        poses = np.repeat(base[None], len(t), axis=0)
        if motion > 0:
            phase = self.rng.uniform(0, 2 * np.pi, 6)
            w = 2 * np.pi * np.array([0.13, 0.21, 0.17, 0.11, 0.19, 0.23])
            wave = np.sin(w * t[:, None] + phase)
            rot = Rotation.from_rotvec(motion * np.radians(15.0) * wave[:, :3]).as_matrix()
            poses[:, :3, :3] = base[:3, :3] @ rot
            poses[:, :3, 3] += motion * 0.04 * wave[:, 3:]
        return poses
