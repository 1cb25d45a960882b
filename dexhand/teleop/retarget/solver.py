"""One NLopt ``LD_SLSQP`` solve of a group of chains' joints (:class:`GroupProblem`).

Reason for the length (about 430 lines): one class whose parts share the solve's state
(the change of variables, the limits given to NLopt, the Hessian reuse, the FK caches and
NLopt's callbacks); split, each part would reach into the others' attributes.
"""

from __future__ import annotations

import math
import time
from array import array
from collections.abc import Callable, Sequence
from math import sumprod
from operator import sub

import nlopt
import numpy as np

from dexhand.robots.model.kinematics import LeanChain
from dexhand.teleop.retarget.config import RetargetConfig
from dexhand.teleop.retarget.terms import Term, add_gauss_newton, add_terms

BOUND_TOL = 1e-8  # radians: a joint this close to a limit counts as on it
# Radians: a solve gives NLopt only the limits this close to its start or to the Gauss-Newton
# step from it (the others cannot bind: each constraint costs SLSQP time). A solve that ends
# beyond a left-out limit is repeated with all of them.
LIMIT_MARGIN = 0.05
# Radians: a finger solve whose start is this close to where the last one computed its
# Gauss-Newton Hessian reuses that Hessian (and its preconditioner) instead of a new one.
REUSE_STEP = 0.05


class GroupProblem:
    """One ``LD_SLSQP`` problem over the joints of a group of chains (4 variables each).

    SLSQP starts with an identity Hessian, so it converges in few evaluations only if the
    variables are well scaled. The solve therefore changes variables to ``x = x_0 + M y`` with
    ``M = L^-T`` for the Cholesky factor ``L`` of the Gauss-Newton Hessian at the warm start
    ``x_0`` (``H = L L^T``): the objective's Hessian in ``y`` is then close to the identity, so
    SLSQP's first step is the Gauss-Newton step, under its own line search. The joint bounds
    become the linear constraints ``lower <= x_0 + M y <= upper``.

    In ``y`` the Gauss-Newton model predicts the decrease still available from a point as
    ``|M^T g|^2 / 2`` (``g`` the gradient with the components that push into an active bound
    removed, which can only overestimate it). When that is below ``cfg.stop_decrease`` the
    point is a solution to the solver's tolerance: at the warm start the NLopt call is skipped,
    and during the solve NLopt is stopped there (``force_stop``) instead of spending one more
    evaluation to see the objective stop changing.

    The callbacks work on Python floats: at 4 to 12 variables numpy's per-call overhead costs
    more than the arithmetic. :class:`~dexhand.teleop.retarget.finger.FingerProblem` is the
    unrolled one-chain case.
    """

    def __init__(
        self, chains: list[LeanChain], lower: np.ndarray, upper: np.ndarray, cfg: RetargetConfig
    ):
        self.chains = chains
        self.n = n = 4 * len(chains)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.lower_list, self.upper_list = self.lower.tolist(), self.upper.tolist()
        self.lower_on = [a + BOUND_TOL for a in self.lower_list]  # "on the limit" below these
        self.upper_on = [b - BOUND_TOL for b in self.upper_list]
        self.lower_near = [a + LIMIT_MARGIN for a in self.lower_list]  # see _limits_near
        self.upper_near = [b - LIMIT_MARGIN for b in self.upper_list]
        self.cfg = cfg
        self.opt = opt = nlopt.opt(nlopt.LD_SLSQP, n)
        opt.set_exceptions_enabled(False)  # a failure is read from the result code
        opt.set_maxeval(cfg.max_evals)
        opt.set_ftol_abs(cfg.ftol_abs)
        opt.set_ftol_rel(cfg.ftol_rel)
        opt.set_xtol_abs(cfg.xtol)
        opt.set_min_objective(self._nlopt_objective)
        self._limits: tuple[tuple[int, bool], ...] = ()  # (joint, upper?) given to NLopt
        self._stack_ready = False  # whether m_stack holds the current M for them
        self.y0 = np.zeros(n)
        self._y0_list = [0.0] * n
        self.terms: list[Term] = []
        self.beta = cfg.beta
        self.stop_decrease = cfg.stop_decrease
        self.skip_decrease = cfg.skip_decrease
        self.q_prev: list[float] = [0.0] * n
        self.deadline: float | None = None
        self.center: list[float] = [0.0] * n
        self.hess: list[list[float]] = [[float(i == j) for j in range(n)] for i in range(n)]
        self.reuse_hessian = False  # whether a solve may reuse the last one's H (see solve)
        self._m_at: list[float] | None = None  # where H and M were last computed
        self.m_rows: list[list[float]] = [[float(i == j) for j in range(n)] for i in range(n)]
        self.m_cols: list[list[float]] = self.m_rows  # x = center + M y; rows and columns of M
        self.m_stack = np.zeros((0, n))  # the limit constraints' Jacobian (rows of +-M)
        self._stack_flat = memoryview(self.m_stack.reshape(-1))  # for cheap refills
        self._cache: tuple[float, list[float]] | None = None
        self._last: tuple[list[float], list[float]] = ([], [])  # (y, x) of the last objective
        self.evals = 0
        self.best_f = math.inf
        self.best_x: list[float] = [0.0] * n
        self.seeded = 0  # seed attempts (statistics)
        self.skipped = 0  # solves whose warm start was already converged (statistics)
        self.stopped = 0  # solves stopped by the predicted-decrease test (statistics)
        self.refits = 0  # solves repeated with all limits (one left out bound; statistics)
        self.seed_wait = 0  # solves left before a seed may be tried again
        self._fk_cache: tuple[list[float] | None, list] = (None, [])  # the last point's FK
        self._fk_best = self._fk_cache  # ... and the best point's of the last solve

    def forget(self) -> None:
        """Drop what carries from one solve to the next (the Hessian kept for reuse, the wait
        before the next seed, the cached FK): the next solve starts as on a fresh problem."""
        self._m_at = None
        self.seed_wait = 0
        self._fk_cache = (None, [])
        self._fk_best = self._fk_cache

    # -- objective ------------------------------------------------------------------------------
    def _kin(self, x: Sequence[float]) -> list:
        """FK of every chain of the group; reuses the last (or best) point's FK for that point.

        A warm start is the previous frame's solution, whose FK the previous solve computed.
        """
        if not isinstance(x, list):
            x = list(x)
        for cached_x, kin in (self._fk_cache, self._fk_best):
            if x == cached_x:
                return kin
        kin = [c.fk(x[4 * i : 4 * i + 4]) for i, c in enumerate(self.chains)]
        self._fk_cache = (list(x), kin)
        return kin

    def value_and_grad(self, x: Sequence[float]) -> tuple[float, list[float]]:
        """The objective (mm^2) and its exact gradient at ``x`` (radians)."""
        kin = self._kin(x)
        d = list(map(sub, x, self.q_prev))
        b2 = 2.0 * self.beta
        grad = [b2 * v for v in d]
        f = add_terms(self.terms, kin, self.beta * sumprod(d, d), grad)
        return f, grad

    def gauss_newton(self, x: Sequence[float]) -> tuple[float, list[float], list[list[float]]]:
        """Objective, gradient and Gauss-Newton Hessian ``2 J^T W J + 2 beta I`` at ``x``."""
        n = self.n
        kin = self._kin(x)
        d = list(map(sub, x, self.q_prev))
        b2 = 2.0 * self.beta
        grad = [b2 * v for v in d]
        hess = [[0.0] * n for _ in range(n)]
        for i in range(n):
            hess[i][i] = b2
        f = add_gauss_newton(self.terms, kin, self.beta * sumprod(d, d), grad, hess)
        for i in range(n):  # mirror the upper triangle
            for j in range(i):
                hess[i][j] = hess[j][i] = hess[i][j] + hess[j][i]
        return f, grad, hess

    # -- change of variables ----------------------------------------------------------------------
    def _x_of(self, y: list[float]) -> list[float]:
        """``x = x_0 + M y``."""
        return [c + sumprod(row, y) for c, row in zip(self.center, self.m_rows, strict=True)]

    def _gy(self, g: list[float]) -> list[float]:
        """``M^T g``: the gradient in ``y``."""
        return [sumprod(col, g) for col in self.m_cols]

    def _set_preconditioner(self, h: list[list[float]]) -> None:
        """``M = L^-T`` for the Cholesky factor ``L`` of ``h`` (diagonal if ``h`` is not SPD)."""
        n = self.n
        low = cholesky(h)
        if low is not None:
            inv = lower_inverse(low)
        else:  # only possible with beta = 0
            inv = [[0.0] * n for _ in range(n)]
            for i in range(n):
                inv[i][i] = 1.0 / math.sqrt(max(h[i][i], 1e-6))
        self.m_cols = inv  # column j of M = L^-T is row j of L^-1
        self.m_rows = [list(col) for col in zip(*inv, strict=True)]
        self._stack_ready = False

    def _m_flat(self) -> list[float]:
        """``M`` flattened by rows."""
        return [v for row in self.m_rows for v in row]

    def _bind_limits(self, limits: tuple[tuple[int, bool], ...]) -> None:
        """Give NLopt the constraints of these limits (joint, upper?) and fill their Jacobian.

        ``x_i <= upper_i`` is ``(M y)_i <= upper_i - x0_i``: row i of M; a lower limit is
        minus that row.
        """
        n = self.n
        if limits != self._limits:
            self.opt.remove_inequality_constraints()
            if limits:
                self.opt.add_inequality_mconstraint(self._nlopt_bounds, [1e-9] * len(limits))
            self.m_stack = np.zeros((len(limits), n))
            self._stack_flat = memoryview(self.m_stack.reshape(-1))
            self._limits = limits
            self._stack_ready = False
        if not self._stack_ready and limits:
            flat = self._m_flat()
            rows = []
            for i, upper in limits:
                row = flat[n * i : n * i + n]
                rows += row if upper else [-v for v in row]
            self._stack_flat[:] = array("d", rows)
        self._stack_ready = True

    def _limits_near(self, x: list[float], gy: list[float]) -> tuple[tuple[int, bool], ...]:
        """The limits that can bind in this solve: those within ``LIMIT_MARGIN`` of the start
        or of the Gauss-Newton step from it (SLSQP's first step; the solve stays near it)."""
        step = self._x_of([-v for v in gy])
        lo, hi = self.lower_near, self.upper_near
        if self._inside(x, lo, hi) and self._inside(step, lo, hi):
            return ()
        out = []
        for i, (v, s, a, b) in enumerate(zip(x, step, lo, hi, strict=True)):
            if v < a or s < a:
                out.append((i, False))
            if v > b or s > b:
                out.append((i, True))
        return tuple(out)

    def _all_limits(self) -> tuple[tuple[int, bool], ...]:
        return tuple((i, upper) for i in range(self.n) for upper in (False, True))

    # -- NLopt callbacks --------------------------------------------------------------------------
    def _converged(
        self, x: list[float], g: list[float], gy: list[float], limit: float | None = None
    ) -> bool:
        """Whether the Gauss-Newton model predicts a decrease below ``limit`` at x
        (default ``stop_decrease``).

        ``gy = M^T g``; ``|gy|^2 / 2 = g^T H^-1 g / 2`` is the model's decrease. Joints at a
        bound whose gradient pushes outward are held there: the decrease is then that of the
        free joints alone, ``g_F^T (H_FF)^-1 g_F / 2``.
        """
        tol = 2.0 * (self.stop_decrease if limit is None else limit)
        if sumprod(gy, gy) < tol:
            return True
        if self._inside(x, self.lower_on, self.upper_on):
            return False  # no joint on a limit
        lo, hi = self.lower_list, self.upper_list
        free = [
            i
            for i, (v, gi, a, b) in enumerate(zip(x, g, lo, hi, strict=True))
            if not ((v <= a + BOUND_TOL and gi > 0.0) or (v >= b - BOUND_TOL and gi < 0.0))
        ]
        if len(free) == self.n:
            return False
        h = self.hess
        low = cholesky([[h[i][j] for j in free] for i in free])
        if low is None:
            return False
        z: list[float] = []  # z = L^-1 g_F, so |z|^2 = g_F^T H_FF^-1 g_F
        for row, i in zip(low, free, strict=True):
            k = len(z)
            z.append((g[i] - sumprod(row[:k], z)) / row[k])
        return sumprod(z, z) < tol

    def _nlopt_objective(self, y: np.ndarray, grad: np.ndarray) -> float:
        cache = self._cache
        if cache is not None:  # SLSQP's first evaluation is at the start: already computed
            f, gy = cache
            self._cache = None
            if grad.size:
                grad[:] = gy
            return f
        self.evals += 1
        yl = y.tolist()
        x = self._x_of(yl)
        self._last = (yl, x)
        f, g = self.value_and_grad(x)
        gy = self._gy(g)  # d f / d y = M^T g
        if f < self.best_f:
            self.best_f, self.best_x = f, x
            self._fk_best = self._fk_cache
            if self.stop_decrease > 0 and self._converged(x, g, gy):
                self.stopped += 1
                self.opt.force_stop()  # a solution to tolerance: skip the confirming step
        if self.deadline is not None and time.perf_counter() > self.deadline:
            self.opt.force_stop()  # the frame's time cap: keep the best point so far
        if grad.size:
            grad[:] = gy
        return f

    def _nlopt_bounds(self, result: np.ndarray, y: np.ndarray, grad: np.ndarray) -> None:
        """``x_i - upper_i <= 0`` / ``lower_i - x_i <= 0`` for the bound limits, x = x0 + M y."""
        yl = y.tolist()
        last_y, x = self._last
        if yl != last_y:  # NLopt evaluates the constraints right after the objective
            x = self._x_of(yl)
        lo, hi = self.lower_list, self.upper_list
        result[:] = [x[i] - hi[i] if upper else lo[i] - x[i] for i, upper in self._limits]
        if grad.size:
            grad[:] = self.m_stack

    # -- the solve --------------------------------------------------------------------------------
    def solve(
        self,
        q0: Sequence[float],
        deadline: float | None = None,
        seed: Callable[[list[float]], list[float]] | None = None,
        start: Sequence[float] | None = None,
    ) -> tuple[list[float], int, bool]:
        """Minimise from the previous solution ``q0``; returns (q, evaluations, ok).

        ``start``: begin the search there instead of at ``q0`` (the step term still pulls
        toward ``q0``): a second solve from another start when the first one stayed poor.

        ``deadline`` (a ``time.perf_counter()`` value) stops the solve early with the best
        point so far. ``seed(q0)`` proposes a global start, tried when the objective at ``q0``
        exceeds ``cfg.seed_above``; the better of the two starts is kept. Never returns a
        non-finite q: a failed solve returns ``q0`` (clipped to the limits).
        """
        lo, hi = self.lower_list, self.upper_list
        x0 = self._clip(q0)
        self.q_prev = x0
        if start is not None:
            x0 = self._clip(start)
        self.deadline = deadline
        m_at = self._m_at
        reuse = m_at is not None and self._near(x0, m_at, REUSE_STEP)
        if reuse:  # the last solve's Hessian (and M) still fit: no new factorisation
            f, g = self.value_and_grad(x0)
            h = self.hess
        else:
            f, g, h = self.gauss_newton(x0)
        self.evals = 1
        x = x0
        if self.seed_wait:
            self.seed_wait -= 1
        elif seed is not None and f > self.cfg.seed_above:
            alt = seed(x0)  # a global start when the warm start looks poor
            fa, ga, ha = self.gauss_newton(alt)
            self.evals += 1
            self.seeded += 1
            if fa < f:
                x, f, g, h = alt, fa, ga, ha
                reuse = False
            else:  # the warm start is as good as the grid: do not look again for a while
                self.seed_wait = self.cfg.seed_every
        if not math.isfinite(f + sum(g)):  # any NaN or inf
            return x0, self.evals, False
        self.center = x
        if not reuse:
            self.hess = h
            self._set_preconditioner(h)
            self._m_at = x if self.reuse_hessian else None
        self.best_f, self.best_x = f, x
        self._fk_best = self._fk_cache
        gy = self._gy(g)
        skip = max(self.stop_decrease, self.skip_decrease)
        if skip > 0 and x is x0 and self._converged(x, g, gy, skip):
            self.skipped += 1  # the warm start is already a solution: no NLopt call
            return x0, self.evals, True
        result = self._optimize(f, gy, x, self._limits_near(x, gy))
        xs = self.best_x  # the best evaluated point: never a line-search trial
        if result > 0 or result in (nlopt.ROUNDOFF_LIMITED, nlopt.FORCED_STOP):
            tol = 1e-7
            if not all(a - tol <= v <= b + tol for v, a, b in zip(xs, lo, hi, strict=True)):
                self.refits += 1  # a limit left out did bind: solve again with all of them
                self.best_f, self.best_x = f, x
                result = self._optimize(f, gy, x, self._all_limits())
                xs = self.best_x
        good = result > 0 or result in (nlopt.ROUNDOFF_LIMITED, nlopt.FORCED_STOP)
        if not good or not math.isfinite(sum(xs)):
            return x0, self.evals, False
        return self._clip(xs), self.evals, True

    def _clip(self, x: Sequence[float]) -> list[float]:
        """``x`` clipped to the joint limits, as a new list."""
        return [
            a if v < a else b if v > b else v
            for v, a, b in zip(x, self.lower_list, self.upper_list, strict=True)
        ]

    @staticmethod
    def _near(x: Sequence[float], ref: Sequence[float], step: float) -> bool:
        """Whether ``|x - ref| < step`` componentwise."""
        for v, r in zip(x, ref, strict=True):
            if not -step < v - r < step:
                return False
        return True

    @staticmethod
    def _inside(x: Sequence[float], lo: list[float], hi: list[float]) -> bool:
        """Whether ``lo < x < hi`` componentwise."""
        for v, a, b in zip(x, lo, hi, strict=True):
            if not a < v < b:
                return False
        return True

    def _optimize(
        self, f: float, gy: list[float], x: list[float], limits: tuple[tuple[int, bool], ...]
    ) -> int:
        """One NLopt run from ``x`` (``f`` its objective, ``gy`` its gradient in ``y``) with
        the constraints of ``limits``; the result code."""
        self._bind_limits(limits)
        self._cache = (f, gy)
        self._last = (self._y0_list, x)
        try:
            self.opt.optimize(self.y0)
            result = self.opt.last_optimize_result()
            if not math.isfinite(self.opt.last_optimum_value()):
                result = nlopt.FAILURE  # NaN objective: the solve is meaningless
        except Exception:  # noqa: BLE001 - any solver error falls back to the warm start
            result = nlopt.FAILURE
        self._cache = None
        return result


def cholesky(a: list[list[float]]) -> list[list[float]] | None:
    """Lower Cholesky factor of a symmetric positive definite matrix (None if it is not)."""
    n = len(a)
    low = [[0.0] * n for _ in range(n)]
    for i in range(n):
        li, ai = low[i], a[i]
        for j in range(i):
            lj = low[j]
            li[j] = (ai[j] - sumprod(li[:j], lj[:j])) / lj[j]
        s = ai[i] - sumprod(li[:i], li[:i])
        if s <= 1e-12:
            return None
        li[i] = math.sqrt(s)
    return low


def lower_inverse(low: list[list[float]]) -> list[list[float]]:
    """Inverse of a lower-triangular matrix (forward substitution on the identity)."""
    n = len(low)
    inv = [[0.0] * n for _ in range(n)]
    for i in range(n):
        li, row = low[i], inv[i]
        d = 1.0 / li[i]
        for j in range(i):
            # row i of L^-1: (e_i - sum_{k<i} L_ik (L^-1)_k) / L_ii, column j
            row[j] = -d * sumprod(li[j:i], [inv[k][j] for k in range(j, i)])
        row[i] = d
    return inv
