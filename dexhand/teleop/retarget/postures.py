"""A held pinch takes the robot's own pinch shape: the pinch postures.

Why: the pinch anchors (:func:`~dexhand.teleop.retarget.terms.anchor_pinches`) move where a
pinch meets to where the robot pinches, but its shape stays the person's: the fingertip and
the thumb tip brought together tip to tip. A finger has one joint more than its tip's place
needs, and at the index's and ring's pinch_object places the tip-to-tip solution turns the
pads past each other: a cube between them slips out when the hand turns (the gesture
teleoperator's pinch_object demonstrations held 3 of 20). The robot's own pinch there (the
scripted expert's, pads facing across the cube) abducts the index 42 degrees toward the
thumb, beyond a person's index; no human pose retargets to it through the fingertip terms.

What it does: a table (``scripts/fit_pinch_postures.py``) holds, per finger, the robot's closed
pinch (pads squeezing a 4 mm cube) at its place plus each offset of a 5 mm grid, +-10 mm per
axis. Per pinching finger ``f``, the person's pinch midpoint off a person's usual one, times
the anchors' gain, is the offset ``d`` (as the anchors move the robot's pinch); the posture at
``d`` is interpolated in the table (trilinear; beyond the grid, the edge posture moved by the
rest). With a weight ``w`` (0 up to a pinch activation of ``POSTURE_FROM``, 1 from
``ANCHOR_FULL``, linear between) the DIP and tip targets of ``f`` and of the thumb move toward
the posture's points, and a DIP-to-palm and a tip-to-palm term of weight ``HOLD_WEIGHT * w``
hold them there (the tip alone leaves a finger a joint free; weight 1 closed too slowly). The
pinch term between the two tips keeps ``1 - w`` of its activation: the posture is already
closed (pads touching, tips 9-17 mm apart), and the term would pull it tip to tip again.
Measured: a closing motion to the posture at a cube's offset holds 39 of 40 pinch_object cubes
without any rehearsal (the same motion to the tip-to-tip pinch held 11 of 30); a synthetic
person's held pinch lands on the table's posture within 0.5 degrees on every joint.
"""

from __future__ import annotations

import math

from dexhand.robots.model.kinematics import LeanChain
from dexhand.teleop.keypoints import DIGIT_KEYPOINTS, TIPS
from dexhand.teleop.retarget.posture_table import load_table
from dexhand.teleop.retarget.terms import ANCHOR_FULL

# The keypoints the terms read (positions in DIGIT_KEYPOINTS: dip, tip) and the robot frames
# at them (F3, F4 of ChainKinematics.frames).
READ = ((2, 3), (3, 4))
# The posture's weight ramps from this pinch activation to ANCHOR_FULL: a thumb resting on a
# curled ring finger (the ASL 2 development photos: activations up to 0.25) keeps the person's
# shape, whose robot tips stay apart (a closed posture's are 6-10 mm apart).
POSTURE_FROM = 0.5 * ANCHOR_FULL
# Weight of the holds at a full posture (per term, against a fingertip-to-palm weight of 1): a
# pinch closes within a few frames, as the pinch term (weight 30) closed it before; the step
# term (beta) would hold a weight-1 target back for ten or more.
HOLD_WEIGHT = 10.0


class PinchPostures:
    """The robot's pinch shapes; see the module docstring.

    ``table``: :func:`load_table`'s name; ``usual``: per finger, a person's usual pinch
    midpoint (scaled mm, palm frame); ``chains``: the robot's ``LeanChain`` per digit in mm;
    ``gain``, ``floor``: the anchors'.
    """

    def __init__(
        self,
        table: str,
        usual: dict[str, tuple[float, ...]],
        chains: dict[str, LeanChain],
        gain: float,
        floor: float,
    ):
        self.step, self.half, grids, _ = load_table(table)
        self.grids = {f: g for f, g in grids.items() if f in usual}
        self.usual = {f: tuple(usual[f]) for f in self.grids}
        self.chains = chains
        self.gain, self.floor = float(gain), float(floor)

    def weights(self, act: dict[str, float]) -> dict[str, float]:
        """Per finger with a posture and a pinch past POSTURE_FROM, the posture's weight."""
        span = ANCHOR_FULL - POSTURE_FROM
        return {
            f: min(1.0, (act[f] - POSTURE_FROM) / span)
            for f in self.grids
            if act.get(f, 0.0) > max(self.floor, POSTURE_FROM)
        }

    def pose_deg(self, finger: str, offset_mm: list[float]) -> list[float]:
        """The table's 8 angles at an offset (mm) from the place, trilinear, clamped to the
        grid."""
        h = self.half
        idx, frac = [], []
        for v in offset_mm:
            u = min(max(v / self.step + h, 0.0), 2.0 * h)
            i = min(int(u), 2 * h - 1)
            idx.append(i)
            frac.append(u - i)
        grid = self.grids[finger]
        out = [0.0] * 8
        for corner in range(8):
            c = [(corner >> b) & 1 for b in range(3)]
            w = 1.0
            for b in range(3):
                w *= frac[b] if c[b] else 1.0 - frac[b]
            if w == 0.0:
                continue
            pose = grid[idx[0] + c[0]][idx[1] + c[1]][idx[2] + c[2]]
            for k in range(8):
                out[k] += w * pose[k]
        return out

    def points(self, finger: str, offset_mm: list[float]) -> dict[str, list]:
        """Per digit (the finger, the thumb), the posture's DIP and tip points (mm) at the
        offset: the table's pose there, moved by what lies beyond the grid."""
        q = [math.radians(v) for v in self.pose_deg(finger, offset_mm)]
        reach = self.half * self.step
        rest = [v - min(max(v, -reach), reach) for v in offset_mm]
        out = {}
        for digit, qd in ((finger, q[:4]), ("thumb", q[4:])):
            origins = self.chains[digit].fk(qd)[0]
            out[digit] = [[origins[frame][i] + rest[i] for i in range(3)] for _, frame in READ]
        return out

    def apply(
        self, kp_person: list, kp_mm: list, act: dict[str, float]
    ) -> tuple[list, dict[str, float], dict[str, float]]:
        """(targets, weights of the holds per digit, the pinch terms' activations): ``kp_mm``
        (the anchored keypoints, nested list, mm) with the pinching digits' DIP and tip
        targets moved toward the postures; ``kp_person`` gives the person's pinch midpoints
        (before the anchors). A held posture takes its pinch term's activation over."""
        w = self.weights(act)
        if not w:
            return kp_mm, {}, act
        out = list(kp_mm)
        thumb_tip = kp_person[TIPS["thumb"]]
        total = max(1.0, sum(w.values()))
        thumb_goal = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
        for f, wf in w.items():
            tip, usual = kp_person[TIPS[f]], self.usual[f]
            offset = [self.gain * (0.5 * (tip[i] + thumb_tip[i]) - usual[i]) for i in range(3)]
            pts = self.points(f, offset)
            _blend(out, DIGIT_KEYPOINTS[f], pts[f], wf)
            for goal, p in zip(thumb_goal, pts["thumb"], strict=True):
                for i in range(3):
                    goal[i] += wf / total * p[i]
        share = sum(w.values()) / total  # of the thumb's targets taken by the postures
        ids = DIGIT_KEYPOINTS["thumb"]
        for (pos, _), goal in zip(READ, thumb_goal, strict=True):
            p = out[ids[pos]]
            out[ids[pos]] = [(1.0 - share) * p[i] + goal[i] for i in range(3)]
        terms = {f: a * (1.0 - w.get(f, 0.0)) for f, a in act.items()}
        holds = {f: HOLD_WEIGHT * wf for f, wf in w.items()}
        return out, {**holds, "thumb": HOLD_WEIGHT * share}, terms


def _blend(out: list, ids: tuple, robot: list, w: float) -> None:
    for (pos, _), r in zip(READ, robot, strict=True):
        p = out[ids[pos]]
        out[ids[pos]] = [(1.0 - w) * p[i] + w * r[i] for i in range(3)]
