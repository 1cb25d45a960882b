"""The one specialised fast path of the retargeter: a one-chain group, unrolled.

Why it exists: most group solves are one chain (every finger, and the thumb when it pinches
nothing), and at 4 variables the generic :class:`~dexhand.teleop.retarget.solver.GroupProblem`
spends most of its time in Python-level loops over terms, columns and matrix rows rather
than in the arithmetic. Measured with benchmarks/bench_retarget.py's method on this machine
(one shared core, same run): the generic problem for the fingers too makes a frame about
25 % slower on synthetic hands (0.57 vs 0.46 ms median) and 45 % slower on the real video
(0.42 vs 0.29 ms); keeping only the unrolled evaluation (:func:`chain_eval`) but the generic
linear algebra still costs 20-45 %. So :class:`FingerProblem` unrolls both: the terms'
value, gradient and Gauss-Newton Hessian for one chain, and the 4x4 change of variables
(``M = L^-T`` as its 10 upper-triangle entries, from :func:`inverse_cholesky4`).

It computes the same problem as :class:`GroupProblem` (tests/teleop/test_retarget.py checks value,
gradient, Hessian and preconditioner against it to round-off).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dexhand.robots.model.kinematics import LeanChain
from dexhand.teleop.retarget.config import RetargetConfig
from dexhand.teleop.retarget.solver import GroupProblem
from dexhand.teleop.retarget.terms import Term


def chain_eval(
    kin: tuple[list, list], terms: list[Term], hessian: bool
) -> tuple[float, list[float], tuple[float, ...]]:
    """The TSV terms of a one-chain group, unrolled: value, gradient and (if ``hessian``)
    the upper triangle ``(h00, h01, h02, h03, h11, h12, h13, h22, h23, h33)`` of the
    Gauss-Newton Hessian ``2 sum_i w_i J_i^T J_i``.

    The same numbers as :func:`~dexhand.teleop.retarget.terms.add_terms` (which serves the
    multi-chain groups); the fingertip is frame F4, terms end at the palm or a frame F_fb of
    the same chain. Joint k's column of ``d(tip - F_fb)/dq`` is ``axis_k x (tip - o)`` with
    ``o = F_fb`` for ``k < fb`` (both points turn) and ``o = F_k`` otherwise.
    """
    origins, axes = kin
    px, py, pz = origins[4]
    tip_cols = []
    for (ox, oy, oz), (ax, ay, az) in zip(origins, axes, strict=False):
        dx, dy, dz = px - ox, py - oy, pz - oz
        tip_cols.append((ay * dz - az * dy, az * dx - ax * dz, ax * dy - ay * dx))
    f = g0 = g1 = g2 = g3 = 0.0
    h00 = h01 = h02 = h03 = h11 = h12 = h13 = h22 = h23 = h33 = 0.0
    for w, tx, ty, tz, _, _, sb, fb in terms:
        if sb < 0:
            rx, ry, rz = tx - px, ty - py, tz - pz
            cols = tip_cols
        else:
            bx, by, bz = origins[fb]
            dx, dy, dz = px - bx, py - by, pz - bz
            rx, ry, rz = tx - dx, ty - dy, tz - dz
            cols = [
                (ay * dz - az * dy, az * dx - ax * dz, ax * dy - ay * dx)
                for ax, ay, az in axes[:fb]
            ] + tip_cols[fb:]
        f += w * (rx * rx + ry * ry + rz * rz)
        (c0x, c0y, c0z), (c1x, c1y, c1z), (c2x, c2y, c2z), (c3x, c3y, c3z) = cols
        w2 = 2.0 * w
        g0 -= w2 * (c0x * rx + c0y * ry + c0z * rz)
        g1 -= w2 * (c1x * rx + c1y * ry + c1z * rz)
        g2 -= w2 * (c2x * rx + c2y * ry + c2z * rz)
        g3 -= w2 * (c3x * rx + c3y * ry + c3z * rz)
        if hessian:
            h00 += w2 * (c0x * c0x + c0y * c0y + c0z * c0z)
            h01 += w2 * (c0x * c1x + c0y * c1y + c0z * c1z)
            h02 += w2 * (c0x * c2x + c0y * c2y + c0z * c2z)
            h03 += w2 * (c0x * c3x + c0y * c3y + c0z * c3z)
            h11 += w2 * (c1x * c1x + c1y * c1y + c1z * c1z)
            h12 += w2 * (c1x * c2x + c1y * c2y + c1z * c2z)
            h13 += w2 * (c1x * c3x + c1y * c3y + c1z * c3z)
            h22 += w2 * (c2x * c2x + c2y * c2y + c2z * c2z)
            h23 += w2 * (c2x * c3x + c2y * c3y + c2z * c3z)
            h33 += w2 * (c3x * c3x + c3y * c3y + c3z * c3z)
    return f, [g0, g1, g2, g3], (h00, h01, h02, h03, h11, h12, h13, h22, h23, h33)


class FingerProblem(GroupProblem):
    """A one-chain group (4 variables: every finger, and the thumb when it pinches nothing).

    The same problem as :class:`GroupProblem` with the hot paths unrolled: the objective via
    :func:`chain_eval`, ``M`` kept as its 10 upper-triangle entries ``m_ij`` (``M = L^-T`` is
    upper triangular), and ``x_0 + M y`` / ``M^T g`` written out. These run for every
    evaluation of most solves, so they are worth the repetition (see the module docstring).
    """

    def __init__(self, chain: LeanChain, lower: np.ndarray, upper: np.ndarray, cfg: RetargetConfig):
        super().__init__([chain], lower, upper, cfg)
        self.chain = chain
        self.reuse_hessian = True  # a finger's weights are fixed: H depends on q alone
        self.m_tri = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0)

    def _kin(self, x: Sequence[float]) -> list:
        if not isinstance(x, list):
            x = list(x)
        for cached_x, kin in (self._fk_cache, self._fk_best):
            if x == cached_x:
                return kin
        kin = [self.chain.fk(x)]
        self._fk_cache = (list(x), kin)
        return kin

    def _evaluate(self, x: Sequence[float], hessian: bool) -> tuple[float, list[float], tuple]:
        """Objective, gradient and (if ``hessian``) the terms' Hessian upper triangle."""
        kin = self._kin(x)
        q0, q1, q2, q3 = self.q_prev
        d0, d1, d2, d3 = x[0] - q0, x[1] - q1, x[2] - q2, x[3] - q3
        beta = self.beta
        b2 = 2.0 * beta
        ft, (g0, g1, g2, g3), h = chain_eval(kin[0], self.terms, hessian)
        f = beta * (d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3) + ft
        return f, [b2 * d0 + g0, b2 * d1 + g1, b2 * d2 + g2, b2 * d3 + g3], h

    def value_and_grad(self, x: Sequence[float]) -> tuple[float, list[float]]:
        f, g, _ = self._evaluate(x, False)
        return f, g

    def gauss_newton(self, x: Sequence[float]) -> tuple[float, list[float], list[list[float]]]:
        f, g, h = self._evaluate(x, True)
        h00, h01, h02, h03, h11, h12, h13, h22, h23, h33 = h
        b2 = 2.0 * self.beta
        hess = [
            [h00 + b2, h01, h02, h03],
            [h01, h11 + b2, h12, h13],
            [h02, h12, h22 + b2, h23],
            [h03, h13, h23, h33 + b2],
        ]
        return f, g, hess

    def _x_of(self, y: list[float]) -> list[float]:
        y0, y1, y2, y3 = y
        c0, c1, c2, c3 = self.center
        m00, m01, m02, m03, m11, m12, m13, m22, m23, m33 = self.m_tri
        return [
            c0 + m00 * y0 + m01 * y1 + m02 * y2 + m03 * y3,
            c1 + m11 * y1 + m12 * y2 + m13 * y3,
            c2 + m22 * y2 + m23 * y3,
            c3 + m33 * y3,
        ]

    def _gy(self, g: list[float]) -> list[float]:
        g0, g1, g2, g3 = g
        m00, m01, m02, m03, m11, m12, m13, m22, m23, m33 = self.m_tri
        return [
            m00 * g0,
            m01 * g0 + m11 * g1,
            m02 * g0 + m12 * g1 + m22 * g2,
            m03 * g0 + m13 * g1 + m23 * g2 + m33 * g3,
        ]

    def _set_preconditioner(self, h: list[list[float]]) -> None:
        tri = inverse_cholesky4(h)
        if tri is None:  # not SPD (only possible with beta = 0): the generic fallback
            GroupProblem._set_preconditioner(self, h)
            rows = self.m_rows
            tri = (*rows[0], *rows[1][1:], *rows[2][2:], rows[3][3])
        self.m_tri = tri
        self._stack_ready = False

    def _m_flat(self) -> list[float]:
        m00, m01, m02, m03, m11, m12, m13, m22, m23, m33 = self.m_tri
        z = 0.0
        return [m00, m01, m02, m03, z, m11, m12, m13, z, z, m22, m23, z, z, z, m33]

    def _clip(self, x: Sequence[float]) -> list[float]:
        v0, v1, v2, v3 = x
        a0, a1, a2, a3 = self.lower_list
        b0, b1, b2, b3 = self.upper_list
        return [
            a0 if v0 < a0 else b0 if v0 > b0 else v0,
            a1 if v1 < a1 else b1 if v1 > b1 else v1,
            a2 if v2 < a2 else b2 if v2 > b2 else v2,
            a3 if v3 < a3 else b3 if v3 > b3 else v3,
        ]

    @staticmethod
    def _inside(x: Sequence[float], lo: list[float], hi: list[float]) -> bool:
        v0, v1, v2, v3 = x
        a0, a1, a2, a3 = lo
        b0, b1, b2, b3 = hi
        return a0 < v0 < b0 and a1 < v1 < b1 and a2 < v2 < b2 and a3 < v3 < b3


def inverse_cholesky4(h: list[list[float]]) -> tuple[float, ...] | None:
    """``M = L^-T`` for the Cholesky factor ``L`` of a 4x4 SPD matrix, unrolled: its upper
    triangle ``(m00, m01, m02, m03, m11, m12, m13, m22, m23, m33)`` (None if not SPD).

    The same numbers as :func:`~dexhand.teleop.retarget.solver.lower_inverse` of
    :func:`~dexhand.teleop.retarget.solver.cholesky`, without the loops: this
    runs once per finger solve. ``x_ij`` below is ``(L^-1)_ij = M_ji``.
    """
    (h00, _, _, _), (h10, h11, _, _), (h20, h21, h22, _), (h30, h31, h32, h33) = h
    if h00 <= 1e-12:
        return None
    l00 = math.sqrt(h00)
    l10, l20, l30 = h10 / l00, h20 / l00, h30 / l00
    s = h11 - l10 * l10
    if s <= 1e-12:
        return None
    l11 = math.sqrt(s)
    l21, l31 = (h21 - l20 * l10) / l11, (h31 - l30 * l10) / l11
    s = h22 - l20 * l20 - l21 * l21
    if s <= 1e-12:
        return None
    l22 = math.sqrt(s)
    l32 = (h32 - l30 * l20 - l31 * l21) / l22
    s = h33 - l30 * l30 - l31 * l31 - l32 * l32
    if s <= 1e-12:
        return None
    x00, x11, x22, x33 = 1.0 / l00, 1.0 / l11, 1.0 / l22, 1.0 / math.sqrt(s)
    x10, x21, x32 = -l10 * x00 * x11, -l21 * x11 * x22, -l32 * x22 * x33
    x20 = -(l20 * x00 + l21 * x10) * x22
    x31 = -(l31 * x11 + l32 * x21) * x33
    x30 = -(l30 * x00 + l31 * x10 + l32 * x20) * x33
    return (x00, x10, x20, x30, x11, x21, x31, x22, x32, x33)
