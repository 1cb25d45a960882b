"""The human hand pose whose retargeting gives a wanted robot pose: the scene operator's hand.

Why it exists: the scene operator (:mod:`dexhand.people.scene_operator`) stands in for a person
at a webcam who watches the robot and corrects their hand until the robot does what they want.
:class:`OperatorHand` does that correction for one seeded human hand (a
:class:`~dexhand.people.synthetic_hand.HandShape`):

1. **inverse of the objective**: the retargeter (paper eq. (1)) matches ``alpha`` times the
   human fingertip-to-wrist and fingertip-to-DIP vectors (palm frame) with the robot's. So for a
   wanted robot pose ``q*`` the human angles of each digit are fitted (a small bounded least
   squares on the human hand's own joints, kept near a relaxed pose) so that ``alpha`` times its
   vectors equal the robot's at ``q*``;
2. **fixed-point correction**: the hand's keypoints are retargeted with the teleoperator's own
   retargeter settings (fixed human size, warm start from the previous pose as the live loop
   has it, ``frames`` solves per keyframe as the live loop makes them), the robot vectors of the
   result are compared with those of ``q*`` and the human targets moved by the difference
   (over ``alpha``); a few steps, the best kept. This also undoes what the pinch terms add when
   the thumb comes near a fingertip, and the fit takes off what the retargeter's pinch anchors
   add to a pinching digit's target (:func:`~dexhand.teleop.retarget.terms.anchor_moves`);
3. **the held pinch adjusted**: a plan that ends in a pinch has its last pose's finger and
   thumb moved (within a person's range of motion) until the retargeted robot's distal links
   lie on the plan's, through the retargeter itself (:meth:`OperatorHand.refine_pinch`); the
   person pinches ``SQUEEZE_MM`` closer than the plan, as one squeezes a held object.

Angles are radians for the human hand (``HandAngles``) and degrees for the robot (as the plan).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from scipy.optimize import least_squares

from dexhand.people.hand_model import FINGER_ROM, THUMB_ROM
from dexhand.people.plan_hand import PlanHand, interpolate, plan_keyframes  # noqa: F401
from dexhand.people.synthetic_hand import (
    HandAngles,
    HandShape,
    finger_points,
    hand_points,
    thumb_points,
)
from dexhand.teleop.keypoints import FINGERS
from dexhand.teleop.palm_frame import _axes
from dexhand.teleop.pinch import hand_size
from dexhand.teleop.retarget.config import RetargetConfig
from dexhand.teleop.retarget.retargeter import Retargeter
from dexhand.teleop.retarget.terms import MM, anchor_moves


def deadline_free(retarget: RetargetConfig, **changes: object) -> RetargetConfig:
    """The settings without the per-frame time limit (``max_time_ms``, a safety net of the live
    loop): on a loaded machine the limit cuts solves short at random, and the operator's
    choice of hand must not depend on the load (episodes are reproducible)."""
    return dataclasses.replace(retarget, max_time_ms=max(retarget.max_time_ms, 1e4), **changes)


ROBOT_DIGITS = ("index", "middle", "ring", "thumb")  # the digits the retargeter reads
# Human joint bounds (rad): a person's range of motion (hand_model.FINGER_ROM, THUMB_ROM),
# MCP hyperextension kept to 25 deg (a hand at a webcam does not bend back that far).
FINGER_LO = np.maximum(FINGER_ROM[0], np.radians([-25.0, -90.0, -90.0, -90.0]))
FINGER_HI = FINGER_ROM[1]
THUMB_LO, THUMB_HI = THUMB_ROM
FINGER_RELAXED = np.radians([10.0, 0.0, 10.0, 5.0])
THUMB_RELAXED = np.radians([0.0, 0.0, 5.0, 5.0])
PINKY_FOLLOWS = 0.5  # the pinky curls this much of the ring finger (away from a ring pinch)
PINCH_GAP_MM = 45.0  # a robot fingertip this near the thumb tip: the operator pinches
PINCH_BISECTIONS = 12  # the robot gap moves about 7 mm per mm of human gap near the release
ANCHOR_ROUNDS = 2  # fits of a pinching hand: the anchor's move follows the pinch it makes
SQUEEZE_MM = 3.0  # how much closer than the plan a person pinches (robot mm)
REFINE_FRAMES = 6  # solves per look at the robot while a pinch is adjusted
REFINE_MM = 2.0  # residual unit of the adjustment: a 2 mm miss weighs as one
REFINE_EVALS = 30  # looks (iterations of the adjustment)
REG = 0.02  # pull toward the relaxed pose (residual per radian, vs. mm / hand size)
AIM_GAP = 0.5  # an aimed pinch closes its tips to this share of the pinch's full-pinch distance
AIM_REG = 0.002  # ... its pull toward the start pose (a 1 mm miss of the aim weighs as 3 degrees)


class OperatorHand:
    """Human angles for wanted robot poses, for one human hand; see the module docstring."""

    def __init__(self, shape: HandShape, retarget: RetargetConfig, hand_config, steps: int = 4):
        self.shape = shape
        open_kp = hand_points(shape, self.relaxed())
        self.size = hand_size(open_kp)
        # The operator's retargeter: the teleoperator's settings with this hand's size known.
        self._settings = deadline_free(retarget, human_size=self.size)
        self.hand_config = hand_config
        self.retargeter = Retargeter(self._settings, hand_config)
        self.alpha = self.retargeter.alpha()
        # The palm frame: wrist, index, middle and pinky MCP do not move with the angles.
        self.axes = _axes(open_kp - open_kp[0], "right")
        self.steps = steps
        ph = retarget.phalanx_weight if "dip" in retarget.phalanx else 0.0
        self.w_dip = float(np.sqrt(ph))

    # -- poses --------------------------------------------------------------------------
    @staticmethod
    def relaxed() -> HandAngles:
        return HandAngles({f: FINGER_RELAXED.copy() for f in FINGERS}, THUMB_RELAXED.copy())

    def keypoints(self, angles: HandAngles) -> np.ndarray:
        """(21, 3) m, the hand's own frame (wrist at the origin)."""
        return hand_points(self.shape, angles)

    def robot_vectors(self, q_deg: np.ndarray) -> dict[str, np.ndarray]:
        """Per digit (2, 3) mm: fingertip-to-wrist and fingertip-to-DIP (IP) of the robot."""
        pts = self.retargeter.robot_points(np.radians(q_deg))
        return {d: np.array([pts[d][4], pts[d][4] - pts[d][3]]) for d in ROBOT_DIGITS}

    def _digit_points(self, digit: str, a: np.ndarray) -> np.ndarray:
        if digit == "thumb":
            return thumb_points(self.shape, a)
        return finger_points(self.shape, digit, a)

    def _fit_digit(
        self, digit: str, target: np.ndarray, x0: np.ndarray, spare: float = 0.0
    ) -> np.ndarray:
        """Human angles of one digit whose scaled palm-frame vectors reach ``target`` (mm),
        through the retargeter's grasp-depth mapping (``spare``: its share taken off)."""
        scale = self.alpha * MM
        norm = 1.0 / (scale * self.size)  # residuals in hand sizes
        curl = self.retargeter.curl

        def residual(a: np.ndarray) -> np.ndarray:
            pts = self._digit_points(digit, a) @ self.axes * scale
            if curl is not None and digit != "thumb":  # the retargeter's grasp-depth mapping
                moved = curl.finger(digit, pts.tolist(), spare)
                pts = pts if moved is None else np.asarray(moved)
            tip, dip = pts[3], pts[3] - pts[2]
            return np.r_[(tip - target[0]) * norm, self.w_dip * (dip - target[1]) * norm,
                         REG * (a - self._rest(digit))]  # fmt: skip

        lo, hi = (THUMB_LO, THUMB_HI) if digit == "thumb" else (FINGER_LO, FINGER_HI)
        sol = least_squares(residual, np.clip(x0, lo, hi), bounds=(lo, hi), xtol=1e-8)
        return sol.x

    @staticmethod
    def _rest(digit: str) -> np.ndarray:
        return THUMB_RELAXED if digit == "thumb" else FINGER_RELAXED

    def fit(
        self,
        targets: dict[str, np.ndarray],
        start: HandAngles,
        moves: dict | None = None,
        act: dict[str, float] | None = None,
    ) -> HandAngles:
        """Human angles reaching per-digit target vectors (mm); the pinky follows the ring.
        ``moves``: per digit, what the retargeter's pinch anchors add to its palm target
        (terms.anchor_moves), taken off before the fit; ``act``: the pinch activations."""
        fingers = dict(start.fingers)
        thumb = start.thumb
        spare: dict[str, float] = {}
        curl = self.retargeter.curl
        if curl is not None:  # as the start pose has it (the fit's rounds follow the change)
            scale = self.alpha * MM
            kp_mm = (self.keypoints(start) @ self.axes * scale).tolist()
            spare = curl.spared(kp_mm, act or {}, scale * self.size)
        for d in ROBOT_DIGITS:
            t = targets[d]
            if moves and d in moves:
                t = np.array([t[0] - np.asarray(moves[d]), t[1]])
            if d == "thumb":
                thumb = self._fit_digit(d, t, start.thumb)
            else:
                fingers[d] = self._fit_digit(d, t, start.fingers[d], spare.get(d, 0.0))
        fingers["pinky"] = PINKY_FOLLOWS * fingers["ring"] * np.array([1.0, 0.0, 1.0, 1.0])
        return HandAngles(fingers, thumb)

    def fit_pinch(
        self, targets: dict[str, np.ndarray], start: HandAngles, q_goal_deg: np.ndarray
    ) -> HandAngles:
        """:meth:`fit`, then :meth:`pinch` where the goal pinches. With pinch anchors the fit
        first assumes a full pinch of the goal's finger, then the pinch the hand makes."""
        r = self.retargeter
        pinch = self.pinch_of(q_goal_deg) if r.anchors else None
        if pinch is None:
            return self.pinch(self.fit(targets, start), q_goal_deg)
        act: dict[str, float] = {pinch[0]: 1.0}
        moves: dict = {}
        angles = start
        for round_ in range(ANCHOR_ROUNDS):
            if round_:  # the pinch the last round's hand makes
                act = r.activations(self.keypoints(angles) @ self.axes)
                moves = self._anchor_moves(angles, act)
            for _ in range(ANCHOR_ROUNDS):  # the move depends on where the fitted hand pinches
                fitted = self.fit(targets, start, moves, act)
                moves = self._anchor_moves(fitted, act)
            angles = self.pinch(fitted, q_goal_deg)
        return angles

    def _anchor_moves(self, angles: HandAngles, act: dict[str, float]) -> dict:
        """What the retargeter's pinch anchors add to each digit's target for this pose."""
        s = self._settings
        kp_mm = (self.keypoints(angles) @ self.axes * self.alpha * MM).tolist()
        return anchor_moves(kp_mm, act, self.retargeter.anchors, s.pinch_anchor_gain, s.pinch_min)

    # -- pinches ----------------------------------------------------------------------------
    def pinch_of(self, q_deg: np.ndarray) -> tuple[str, float] | None:
        """(finger, robot tip gap mm) when the robot pose pinches: a fingertip within
        PINCH_GAP_MM of the thumb tip (the nearest finger), else None."""
        pts = self.retargeter.robot_points(np.radians(q_deg))
        gaps = {f: float(np.linalg.norm(pts[f][4] - pts["thumb"][4])) for f in ROBOT_DIGITS[:3]}
        finger = min(gaps, key=gaps.get)
        return (finger, gaps[finger]) if gaps[finger] < PINCH_GAP_MM else None

    def _thumb_at(self, angles: HandAngles, finger: str, gap_m: float) -> HandAngles:
        """The thumb moved so its tip is ``gap_m`` from ``finger``'s tip, on the side where the
        fit had it (a human pinch: the retargeter's pinch terms read the gap, not the place)."""
        tip_f = finger_points(self.shape, finger, angles.fingers[finger])[3]
        away = thumb_points(self.shape, angles.thumb)[3] - tip_f
        target = tip_f + gap_m * away / max(float(np.linalg.norm(away)), 1e-9)

        def residual(a: np.ndarray) -> np.ndarray:
            tip = thumb_points(self.shape, a)[3]
            return np.r_[(tip - target) / self.size, 0.01 * (a - angles.thumb)]

        sol = least_squares(residual, angles.thumb, bounds=(THUMB_LO, THUMB_HI), xtol=1e-8)
        return HandAngles(angles.fingers, sol.x)

    def pinch(self, angles: HandAngles, q_goal_deg: np.ndarray, frames: int = 8) -> HandAngles:
        """For a pinching robot pose: the human thumb-to-fingertip gap (bisection) at which the
        retargeted robot's gap (``frames`` solves from the goal) is the wanted one. The pinch
        terms shrink the robot's gap toward zero as the human's closes, so a person pinching a
        small cube keeps their fingers apart by what the robot shows them."""
        pinch = self.pinch_of(q_goal_deg)
        if pinch is None:
            return angles
        finger, want = pinch
        want = max(0.0, want - SQUEEZE_MM)  # a person squeezes a held object a little more
        # human metres: out to where the pinch gates let go (a person opens until it does)
        release = 1.2 * self._settings.pinch_thresholds.open * self.size
        lo, hi = 0.0, max(PINCH_GAP_MM / (self.alpha * MM) * 1.5, release)
        best = angles
        for _ in range(PINCH_BISECTIONS):
            mid = 0.5 * (lo + hi)
            trial = self._thumb_at(angles, finger, mid)
            pts = self.retargeter.robot_points(np.radians(self._settle(trial, q_goal_deg, frames)))
            got = float(np.linalg.norm(pts[finger][4] - pts["thumb"][4]))
            best = trial
            if got < want:
                lo = mid
            else:
                hi = mid
        return best

    def _settle(self, angles: HandAngles, q_deg: np.ndarray, frames: int) -> np.ndarray:
        r = self.retargeter
        r.q = np.clip(np.radians(q_deg), r.lower, r.upper)
        kp = self.keypoints(angles)
        for _ in range(frames):
            q = r.retarget(kp, "right")
        return np.degrees(q)

    # -- the correction loop --------------------------------------------------------------
    def simulate(self, frames: list[HandAngles], q0_deg: np.ndarray) -> np.ndarray:
        """(T, 16) degrees: the live retargeter's output for these hand poses, one solve per
        frame, warm-started from the frame before (from ``q0_deg`` at the first). A fresh
        retargeter, as the teleoperator's for a new person: a solve depends on more than the
        warm start (seed-table restarts wait after one that did not help, a Hessian is reused
        near the last start), so a used one would answer as the live loop does not."""
        r = Retargeter(self._settings, self.hand_config)
        r.reset(np.clip(np.radians(q0_deg), r.lower, r.upper))
        return np.degrees([r.retarget(self.keypoints(a), "right") for a in frames])

    def points_error(self, q_deg: np.ndarray, goal_deg: np.ndarray) -> float:
        """Largest distance (mm) between the robot's joint origins (F1..F4 of every chain) at
        ``q_deg`` and at ``goal_deg``: where the links are, which is what touches the object."""
        a = self.retargeter.robot_points(np.radians(q_deg))
        b = self.retargeter.robot_points(np.radians(goal_deg))
        return max(float(np.linalg.norm(a[d][1:] - b[d][1:], axis=-1).max()) for d in a)

    def follow(
        self,
        plan_deg: np.ndarray,
        keys: list[int],
        settle: int,
        simulate: Callable[[list[HandAngles]], np.ndarray] | None = None,
        to_the_end: bool = False,
    ) -> PlanHand:
        """Human hand poses for every tick of ``plan_deg`` (T, 16 degrees): a pose per keyframe
        tick in ``keys`` (linear between them, held after the last), corrected ``steps`` times
        by what the simulated live retargeter made of the whole sequence. The last keyframe is
        judged ``settle`` ticks after it, once the hand has been still, or (``to_the_end``) at
        the plan's end: a person who watched the robot through the hold, where the retargeter
        may leave a held pose for a branch that matches the hand better 20-30 ticks into it
        (on grasp_hold, an open thumb curled 77 degrees onto the ball). ``simulate`` maps the
        poses to the robot's answer (default: :meth:`simulate`, noise-free, from the plan's
        start); the scene operator passes its exact replica of the live teleoperator."""
        if simulate is None:
            q0 = plan_deg[0]

            def simulate(frames: list[HandAngles]) -> np.ndarray:
                return self.simulate(frames, q0)

        n = len(plan_deg)
        goals = [self.robot_vectors(plan_deg[k]) for k in keys]
        targets = [{d: v.copy() for d, v in g.items()} for g in goals]
        poses: list[HandAngles] = []
        start = self.relaxed()
        for t, k in zip(targets, keys, strict=True):
            start = self.fit_pinch(t, start, plan_deg[k])
            poses.append(start)
        judge = [*keys[:-1], n - 1 if to_the_end else min(n - 1, keys[-1] + settle)]
        best: PlanHand | None = None
        best_poses = poses

        def judged(poses: list[HandAngles]) -> PlanHand:
            frames = interpolate(poses, keys, n)
            robot = simulate(frames)
            pairs = zip(judge, keys, strict=True)
            errors = [self.points_error(robot[j], plan_deg[k]) for j, k in pairs]
            return PlanHand(frames, robot, errors, errors[-1] + float(np.mean(errors)))

        for step in range(self.steps + 1):
            got_hand = judged(poses)
            robot = got_hand.robot_deg
            if best is None or got_hand.score < best.score:
                best, best_poses = got_hand, list(poses)
            if step == self.steps:
                break
            for i, (j, goal) in enumerate(zip(judge, goals, strict=True)):
                got = self.robot_vectors(robot[j])
                for d in ROBOT_DIGITS:
                    shift = targets[i][d] + (goal[d] - got[d]) - goal[d]
                    targets[i][d] = goal[d] + np.clip(shift, -MAX_SHIFT_MM, MAX_SHIFT_MM)
                poses[i] = self.fit_pinch(targets[i], poses[i], plan_deg[keys[i]])
        assert best is not None
        pinch = self.pinch_of(plan_deg[keys[-1]])
        if pinch is not None:  # the held pinch, adjusted last while watching the robot
            last = self.refine_pinch(best_poses[-1], plan_deg[keys[-1]], pinch[0])
            trial = judged([*best_poses[:-1], last])
            if trial.score < best.score:
                best = trial
        return best

    def aim_pinch(
        self, finger: str, offset_mm: np.ndarray, start: HandAngles, gap_share: float = AIM_GAP
    ) -> HandAngles:
        """A full pinch of ``finger`` held where the retargeter's pinch posture lands
        ``offset_mm`` from the robot's place (retarget/postures.py): the finger's and the
        thumb's angles (within a person's range, near ``start``) whose tips meet, closed well
        inside the pinch's distance gate, at a person's usual pinch midpoint plus the offset
        over the anchors' gain. A person who knows how this robot pinches aims it so."""
        r = self.retargeter
        post = r.postures
        scale = self.alpha * MM
        size = scale * self.size
        want = np.asarray(post.usual[finger]) + np.asarray(offset_mm) / max(post.gain, 1e-9)
        gap = gap_share * self._settings.pinch_thresholds.close * size
        x0 = np.r_[start.fingers[finger], start.thumb]

        def residual(x: np.ndarray) -> np.ndarray:
            tip_f = finger_points(self.shape, finger, x[:4])[3] @ self.axes * scale
            tip_t = thumb_points(self.shape, x[4:])[3] @ self.axes * scale
            mid = 0.5 * (tip_f + tip_t)
            closed = float(np.linalg.norm(tip_f - tip_t)) - gap
            return np.r_[(mid - want) / size, closed / size, AIM_REG * (x - x0)]

        lo, hi = np.r_[FINGER_LO, THUMB_LO], np.r_[FINGER_HI, THUMB_HI]
        sol = least_squares(residual, np.clip(x0, lo, hi), bounds=(lo, hi), xtol=1e-8)
        return HandAngles({**start.fingers, finger: sol.x[:4]}, sol.x[4:])

    def refine_pinch(self, angles: HandAngles, q_goal_deg: np.ndarray, finger: str) -> HandAngles:
        """The held pinch adjusted by watching the robot: the finger's and the thumb's angles
        (within a person's range) moved until the retargeted robot's two distal links (DIP and
        tip points) lie where the goal has them, as a person nudges their pinch onto the
        object. A bounded least squares through the retargeter itself (settled from the goal,
        a fresh solver state per look, so that the answer does not depend on earlier looks)."""
        r = self.retargeter
        want = r.robot_points(np.radians(q_goal_deg))
        x0 = np.r_[angles.fingers[finger], angles.thumb]
        lo, hi = np.r_[FINGER_LO, THUMB_LO], np.r_[FINGER_HI, THUMB_HI]

        def pose(x: np.ndarray) -> HandAngles:
            return HandAngles({**angles.fingers, finger: x[:4]}, x[4:])

        def residual(x: np.ndarray) -> np.ndarray:
            r.reset(np.radians(q_goal_deg))
            kp = self.keypoints(pose(x))
            for _ in range(REFINE_FRAMES):
                q = r.retarget(kp, "right")
            pts = r.robot_points(q)
            err = [pts[d][3:5] - want[d][3:5] for d in (finger, "thumb")]
            return np.r_[np.ravel(err) / REFINE_MM, REG * (x - x0)]

        sol = least_squares(residual, np.clip(x0, lo, hi), bounds=(lo, hi), diff_step=0.02,
                            max_nfev=REFINE_EVALS)  # fmt: skip
        return pose(sol.x)


MAX_SHIFT_MM = 40.0  # the correction of a target vector stays within this (robot mm)
