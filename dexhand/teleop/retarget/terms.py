"""The objective's task-space vectors (TSVs): which terms a frame has, and their evaluation.

Every TSV is the difference of two points, so every term is one :class:`Term`
``weight * || target - (o(a) - o(b)) ||^2`` (mm of the robot hand): fingertip-to-palm and
fingertip-to-phalanx per chain, and thumb-tip-to-fingertip per pinching finger.
:class:`TermBuilder` makes them from the palm-frame human keypoints. Any group's terms are
evaluated here: :func:`add_terms` (value and gradient, every evaluation) and
:func:`add_gauss_newton` (also the Gauss-Newton Hessian, from the explicit Jacobian columns of
:func:`term_columns`, once per solve). The one-chain groups have one unrolled fast path,
:func:`dexhand.teleop.retarget.finger.chain_eval`.

Why the gradient has two formulas here (``axis . (arm x r)`` in :func:`_accumulate`,
``(axis x arm) . r`` from the columns): they agree to round-off, but not bit for bit, and the
solver's stopping tests turn a last-bit change of the gradient into a change of the output at
the solver's tolerance (measured on the shared video with the column formula for both:
0.01 deg typical, and one 48-frame stretch in another local minimum, up to 81 deg). One
formula for both is therefore a behaviour change, not a refactor.

Kinematics ``kin`` is one ``LeanChain.fk`` result per chain of the group, (origins of
F0..F4, signed joint axes), in mm.
"""

from __future__ import annotations

from typing import NamedTuple

from dexhand.teleop.keypoints import DIGIT_KEYPOINTS, TIPS
from dexhand.teleop.pinch import PINCH_FINGERS
from dexhand.teleop.retarget.config import CHAINS, PHALANX, RetargetConfig

MM = 1000.0  # the objective's lengths are mm of the robot hand
TIP_FRAME = 4  # the robot frame whose origin is the fingertip (F4 of ChainKinematics.frames)


class Term(NamedTuple):
    """One TSV term ``weight * || target - (o(a) - o(b)) ||^2`` (mm).

    ``o(a)`` is the origin of frame ``frame_a`` of the group's chain ``slot_a``; ``slot_b`` =
    -1 is the palm origin (the wrist).
    """

    weight: float
    tx: float
    ty: float
    tz: float
    slot_a: int
    frame_a: int
    slot_b: int = -1
    frame_b: int = 0


class TermBuilder:
    """The terms of a frame from its palm-frame keypoints (mm, scaled by alpha).

    ``names``: the hand's chains in servo-ID order (the order of the finger groups).
    """

    def __init__(self, cfg: RetargetConfig, names: list[str]):
        self.cfg = cfg
        self.names = list(names)
        self._recipes = {n: self._recipe(n) for n in CHAINS}  # the terms' fixed parts

    def _recipe(self, name: str) -> tuple[int, float, list[tuple[float, int, int]]]:
        """(tip keypoint, palm weight, [(weight, base keypoint, robot frame)]) of a chain."""
        cfg = self.cfg
        ids = DIGIT_KEYPOINTS[name]
        scale = cfg.thumb_weight if name == "thumb" else 1.0
        phalanx = []
        if cfg.phalanx_weight > 0:
            for ph in cfg.phalanx:
                frame, pos = PHALANX[ph]
                phalanx.append((scale * cfg.phalanx_weight, ids[pos], frame))
        return ids[3], scale * cfg.palm_weight, phalanx

    def chain_terms(self, name: str, kp_mm: list, slot: int) -> list[Term]:
        """Fingertip-to-palm and fingertip-to-phalanx terms of one chain.

        ``kp_mm``: palm-frame keypoints scaled by alpha, mm, as a (21, 3) nested list.
        """
        tip, w_palm, phalanx = self._recipes[name]
        tx, ty, tz = kp_mm[tip]
        terms = [Term(w_palm, tx, ty, tz, slot, TIP_FRAME)]
        for w, base, frame in phalanx:
            bx, by, bz = kp_mm[base]
            terms.append(Term(w, tx - bx, ty - by, tz - bz, slot, TIP_FRAME, slot, frame))
        return terms

    def pinch_term(self, finger: str, activation: float, kp_mm: list, slot: int) -> Term:
        """Fingertip-minus-thumb-tip toward the human vector shrunk by ``1 - activation``;
        the thumb is slot 0 of its group."""
        fx, fy, fz = kp_mm[TIPS[finger]]
        tx, ty, tz = kp_mm[TIPS["thumb"]]
        s = 1.0 - activation
        w = self.cfg.pinch_weight * activation
        return Term(w, s * (fx - tx), s * (fy - ty), s * (fz - tz), slot, TIP_FRAME, 0, TIP_FRAME)

    def groups(self, activations: dict[str, float]) -> list[tuple[tuple[str, ...], list[str]]]:
        """(chains of the group, its pinching fingers): the thumb group first.

        Every term involves one chain except the pinch terms, which couple the thumb with
        the pinching finger: so the groups are independent problems.
        """
        pinched = [f for f in PINCH_FINGERS if activations.get(f, 0.0) > self.cfg.pinch_min]
        out = [(("thumb", *pinched), pinched)]
        out += [((n,), []) for n in self.names if n != "thumb" and n not in pinched]
        return out

    def group_terms(
        self,
        group: tuple[str, ...],
        pinched: list[str],
        kp_mm: list,
        act: dict[str, float],
        holds: dict[str, float] | None = None,
    ) -> list[Term]:
        """The group's terms; ``holds``: per digit, the weight of a DIP-to-palm and a
        tip-to-palm term (a held pinch posture pins both points: retarget/postures.py)."""
        terms = [t for i, n in enumerate(group) for t in self.chain_terms(n, kp_mm, i)]
        terms += [self.pinch_term(f, act[f], kp_mm, group.index(f)) for f in pinched]
        for i, n in enumerate(group):
            if holds and holds.get(n, 0.0) > 0.0:
                ids = DIGIT_KEYPOINTS[n]
                for frame, pos in (PHALANX["dip"], (TIP_FRAME, 3)):
                    x, y, z = kp_mm[ids[pos]]
                    terms.append(Term(holds[n], x, y, z, i, frame))
        return terms


def term_columns(term: Term, kin: list) -> tuple[tuple, list[tuple[int, tuple]]]:
    """Residual of one term and the non-zero columns ``(variable, d(o(a) - o(b)) / dq_k)``.

    Joint k turns about ``axis_k`` through ``o_k``; when both points turn with it (same
    chain, ``k < frame_b``) the arm is ``o(a) - o(b)``.
    """
    w, tx, ty, tz, sa, fa, sb, fb = term
    origins, axes = kin[sa]
    pax, pay, paz = origins[fa]
    if sb < 0:
        pbx = pby = pbz = 0.0
    else:
        pbx, pby, pbz = kin[sb][0][fb]
    same = sa == sb
    cols = []
    for k in range(fa):
        if same and k < fb:
            dx, dy, dz = pax - pbx, pay - pby, paz - pbz
        else:
            ox, oy, oz = origins[k]
            dx, dy, dz = pax - ox, pay - oy, paz - oz
        ax, ay, az = axes[k]
        cols.append((4 * sa + k, (ay * dz - az * dy, az * dx - ax * dz, ax * dy - ay * dx)))
    if sb >= 0 and not same:
        origins, axes = kin[sb]
        for k in range(fb):
            ox, oy, oz = origins[k]
            dx, dy, dz = pbx - ox, pby - oy, pbz - oz
            ax, ay, az = axes[k]
            cols.append((4 * sb + k, (az * dy - ay * dz, ax * dz - az * dx, ay * dx - ax * dy)))
    return (tx - pax + pbx, ty - pay + pby, tz - paz + pbz), cols


def _accumulate(term: Term, kin: list, grad: list[float]) -> float:
    """Add one term's gradient into ``grad`` (as ``axis . (arm x r)``); return its value."""
    w, tx, ty, tz, sa, fa, sb, fb = term
    origins, axes = kin[sa]
    pax, pay, paz = origins[fa]
    if sb < 0:
        pbx = pby = pbz = 0.0
    else:
        pbx, pby, pbz = kin[sb][0][fb]
    rx, ry, rz = tx - pax + pbx, ty - pay + pby, tz - paz + pbz
    c = -2.0 * w
    same = sa == sb
    base = 4 * sa
    for k in range(fa):
        if same and k < fb:  # both points turn with joint k: the arm is o(a) - o(b)
            dx, dy, dz = pax - pbx, pay - pby, paz - pbz
        else:
            ox, oy, oz = origins[k]
            dx, dy, dz = pax - ox, pay - oy, paz - oz
        ax, ay, az = axes[k]
        # r . (axis x d) = axis . (d x r)
        grad[base + k] += c * (
            ax * (dy * rz - dz * ry) + ay * (dz * rx - dx * rz) + az * (dx * ry - dy * rx)
        )
    if sb >= 0 and not same:
        origins, axes = kin[sb]
        base = 4 * sb
        for k in range(fb):
            ox, oy, oz = origins[k]
            dx, dy, dz = pbx - ox, pby - oy, pbz - oz
            ax, ay, az = axes[k]
            grad[base + k] -= c * (
                ax * (dy * rz - dz * ry) + ay * (dz * rx - dx * rz) + az * (dx * ry - dy * rx)
            )
    return w * (rx * rx + ry * ry + rz * rz)


def add_terms(terms: list[Term], kin: list, f: float, grad: list[float]) -> float:
    """Add the terms' value to ``f`` (returned) and their gradient into ``grad`` (in place;
    it arrives holding the smoothness term's): the per-evaluation path of a group."""
    for term in terms:
        f += _accumulate(term, kin, grad)
    return f


def add_gauss_newton(
    terms: list[Term], kin: list, f: float, grad: list[float], hess: list[list[float]]
) -> float:
    """:func:`add_terms` plus the upper triangle of the Gauss-Newton Hessian
    ``2 sum_i w_i J_i^T J_i`` into ``hess`` (``row[j]`` for ``j >= i``: columns come in
    increasing order), from the explicit columns of :func:`term_columns`; once per solve."""
    for term in terms:
        (rx, ry, rz), cols = term_columns(term, kin)
        w = term.weight
        w2 = 2.0 * w
        f += w * (rx * rx + ry * ry + rz * rz)
        for a, (i, (jx, jy, jz)) in enumerate(cols):
            grad[i] -= w2 * (jx * rx + jy * ry + jz * rz)
            row = hess[i]
            for j, (kx, ky, kz) in cols[a:]:
                row[j] += w2 * (jx * kx + jy * ky + jz * kz)
    return f


def anchor_places(
    cfg: RetargetConfig, robot_size_mm: float
) -> dict[str, tuple[tuple[float, ...], tuple[float, ...]]]:
    """Per anchored finger: (the robot's pinch place, a person's pinch midpoint) in robot mm
    (the midpoint is kept in hand sizes, so times the robot's size)."""
    return {
        f: (tuple(a.robot_mm), tuple(robot_size_mm * h for h in a.human))
        for f, a in (cfg.pinch_anchors or {}).items()
    }


# A pinch activation from which the anchor's move is whole: the gates other than the distance
# (nearest, shape) read 0.6-0.9 on clear pinches of real and synthetic hands, and a robot
# pinch that slid with them would leave a held object.
ANCHOR_FULL = 0.5


def anchor_moves(
    kp_mm: list, act: dict[str, float], places: dict, gain: float, floor: float
) -> dict[str, tuple[float, float, float]]:
    """Per moved digit, its keypoints' move (mm) for these keypoints and pinch activations.

    A pinch of anchored finger f with weight ``w = min(1, activation / ANCHOR_FULL)`` moves
    f's keypoints by ``w * (place - mid + gain * (mid - usual))`` (``mid``: where the thumb and
    f meet now, ``usual``: a person's usual meeting point): a usual pinch lands on the robot's
    place, and moving one's pinch by d moves the robot's by ``gain * d``. The thumb takes the
    weighted mean of the moves of the fingers it pinches."""
    thumb = kp_mm[TIPS["thumb"]]
    moves: dict[str, tuple[float, float, float]] = {}
    weights: dict[str, float] = {}
    for f, (place, usual) in places.items():
        a = act.get(f, 0.0)
        if a <= floor:
            continue
        w = min(1.0, a / ANCHOR_FULL)
        tip = kp_mm[TIPS[f]]
        mid = [0.5 * (tip[i] + thumb[i]) for i in range(3)]
        moves[f] = tuple(w * (place[i] - mid[i] + gain * (mid[i] - usual[i])) for i in range(3))  # type: ignore[assignment]
        weights[f] = w
    if moves:
        total = max(1.0, sum(weights.values()))
        moves["thumb"] = tuple(  # type: ignore[assignment]
            sum(moves[f][i] for f in weights) / total for i in range(3)
        )
    return moves


def anchor_pinches(
    kp_mm: list, act: dict[str, float], places: dict, gain: float, floor: float
) -> list:
    """The keypoints (mm, nested list) with each pinching digit moved toward its anchor.

    Why: where a person's thumb meets a fingertip is not where this robot's can (a human ring
    pinch meets over the ring side of the palm; the robot's thumb reaches the ring tip only with
    the ring abducted toward it, about 70 degrees). So a pinch moves both digits' keypoints
    (:func:`anchor_moves`): the distances between the two, and so the pinch gates and the pinch
    terms, are unchanged; the targets of where they meet are the robot's."""
    moves = anchor_moves(kp_mm, act, places, gain, floor)
    if not moves:
        return kp_mm
    out = [list(p) for p in kp_mm]
    for digit, (dx, dy, dz) in moves.items():
        for k in DIGIT_KEYPOINTS[digit]:
            p = out[k]
            p[0] += dx
            p[1] += dy
            p[2] += dz
    return out
