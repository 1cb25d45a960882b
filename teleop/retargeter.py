"""Optimisation-based retargeting of human hand keypoints to robot joint angles (paper eq. (1)).

Per frame t, with task-space vectors (TSVs) f_i of the human (keypoints, palm frame) and of
the robot (forward kinematics), in millimetres of the robot hand:

    min_q  sum_i w_i || alpha f_i^H - f_i^R(q) ||^2  +  beta || q - q_{t-1} ||^2
    s.t.   q_lower <= q <= q_upper

TSVs: fingertip-to-palm (the palm origin is the wrist) and fingertip-to-phalanx (a
configurable list of ``mcp``, ``pip``, ``dip``) for thumb, index, middle and ring; alpha is the
robot/human hand-size ratio unless overridden. Pinches (see :mod:`dexhand.teleop.pinch`) add a
thumb-tip-to-fingertip TSV per pinching finger whose human target is shrunk toward zero and
whose weight grows with the pinch activation.

Structure: every term involves one chain, except the pinch terms, which couple the thumb with
the pinching finger(s). So the 16-DoF problem is split *exactly* into independent groups: each
non-pinching finger alone (4 DoF) and the thumb together with its pinching fingers (4, 8, ...
DoF). Each group is one NLopt ``LD_SLSQP`` solve with the analytic gradient, warm-started from
the previous frame, in variables preconditioned by the Gauss-Newton Hessian there (see
:class:`GroupProblem`); a coarse grid of the chain's joint space (:class:`SeedTable`) offers a
restart when the warm start is poor. The FK and Jacobians are
:class:`dexhand.robots.kinematics.ChainKinematics`'s, evaluated for one configuration in plain
floats by :class:`LeanChain` (numpy's per-call overhead dominates at 4 joints). The value
NLopt minimises is exactly the one whose gradient it is given (the smoothness term included).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

import nlopt
import numpy as np
import yaml

from dexhand.robots.hand_config import HandConfig, load_hand_config
from dexhand.robots.kinematics import ChainKinematics
from dexhand.teleop.pinch import PINCH_FINGERS, PinchThresholds, hand_size, pinch_activations

# MediaPipe indices of each chain's keypoints (base, pip-like, dip-like, tip); thumb: (cmc,
# mcp, ip, tip).
HUMAN_CHAIN_KEYPOINTS: dict[str, tuple[int, int, int, int]] = {
    "thumb": (1, 2, 3, 4),
    "index": (5, 6, 7, 8),
    "middle": (9, 10, 11, 12),
    "ring": (13, 14, 15, 16),
}
# Fingertip-to-phalanx TSVs: name -> (robot frame of ChainKinematics.frames, position in the
# chain's keypoint tuple). F0 is the chain base (finger MCP / thumb CMC), F2 the q4 axis
# (finger PIP / thumb MCP), F3 the q5 axis (finger DIP / thumb IP).
PHALANX: dict[str, tuple[int, int]] = {"mcp": (0, 0), "pip": (2, 1), "dip": (3, 2)}
TIP = 4
WRIST = 0
CHAINS = ("index", "middle", "ring", "thumb")
MM = 1000.0


def default_config_path() -> Path:
    return Path(str(resources.files("dexhand.configs") / "retarget" / "default.yaml"))


@dataclass
class RetargetConfig:
    """Retargeter settings; lengths in mm of the robot hand, angles in radians."""

    alpha: float | None = None  # human -> robot scale; None: robot size / human size
    beta: float = 100.0  # mm^2 per rad^2 of step from the previous solution
    palm_weight: float = 1.0  # fingertip-to-palm TSVs
    phalanx: tuple[str, ...] = ("dip",)  # fingertip-to-phalanx TSVs (mcp, pip, dip)
    phalanx_weight: float = 0.05
    thumb_weight: float = 1.0  # multiplies the thumb's own TSVs
    pinch: bool = True
    pinch_weight: float = 30.0  # weight of a thumb-to-fingertip TSV at full activation
    pinch_min: float = 1e-3  # activations below this are ignored (no coupling)
    pinch_thresholds: PinchThresholds = field(default_factory=PinchThresholds)
    seed_chains: tuple[str, ...] = CHAINS  # chains that may restart from a seed table
    seed_above: float = 200.0  # mm^2: warm-start objective above which a seed is tried
    seed_every: int = 5  # after a seed that did not help, solves to wait before another
    seed_steps: int = 6  # grid points per joint of the seed tables
    max_evals: int = 30  # per group solve
    max_time_ms: float = 20.0  # per frame, all groups together (a safety net)
    xtol: float = 0.05  # SLSQP stops when a step is below this in the scaled variables
    ftol_abs: float = 0.05  # mm^2: ... or the objective changes less than this
    ftol_rel: float = 1e-4  # ... or less than this fraction
    size_frames: int = 30  # valid frames averaged (median) for the hand-size estimate
    human_size: float | None = None  # m; fixes the estimate (e.g. from ``calibrate``)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "retarget config") -> RetargetConfig:
        if not isinstance(data, dict):
            raise ValueError(f"{source}: expected a mapping of retarget settings")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{source}: unknown settings {unknown}; known: {sorted(known)}")
        data = dict(data)
        for key in ("phalanx", "seed_chains"):
            if key in data:
                data[key] = tuple(data[key] or ())
        if "pinch_thresholds" in data:
            th = data["pinch_thresholds"] or {}
            tknown = {f.name for f in fields(PinchThresholds)}
            if not isinstance(th, dict) or set(th) - tknown:
                raise ValueError(f"{source}: pinch_thresholds takes {sorted(tknown)}, got {th!r}")
            data["pinch_thresholds"] = PinchThresholds(**{k: float(v) for k, v in th.items()})
        try:
            cfg = cls(**data)
        except TypeError as err:
            raise ValueError(f"{source}: {err}") from err
        cfg.validate(source)
        return cfg

    @classmethod
    def from_yaml(cls, path: str | Path) -> RetargetConfig:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: retarget config not found")
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as err:
            raise ValueError(f"{path}: not valid YAML: {err}") from err
        if isinstance(data, dict) and "retargeter" in data:
            data = data["retargeter"]
        return cls.from_dict(data, str(path))

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["phalanx"] = list(self.phalanx)
        out["seed_chains"] = list(self.seed_chains)
        return out

    def validate(self, source: str = "retarget config") -> None:
        def need(ok: bool, what: str) -> None:
            if not ok:
                raise ValueError(f"{source}: {what}")

        bad = [p for p in self.phalanx if p not in PHALANX]
        need(not bad, f"phalanx {bad} not among {sorted(PHALANX)}")
        for name in ("alpha", "human_size"):
            v = getattr(self, name)
            need(v is None or (_finite(v) and v > 0), f"{name} must be a positive number or null")
        for name in ("beta", "palm_weight", "phalanx_weight", "thumb_weight", "pinch_weight"):
            v = getattr(self, name)
            need(_finite(v) and v >= 0, f"{name} must be a number >= 0, got {v!r}")
        need(self.palm_weight > 0, "palm_weight must be > 0")
        need(isinstance(self.max_evals, int) and self.max_evals >= 2, "max_evals must be >= 2")
        need(_finite(self.max_time_ms) and self.max_time_ms > 0, "max_time_ms must be > 0")
        need(self.xtol > 0 and self.ftol_abs > 0, "xtol and ftol_abs must be > 0")
        need(self.ftol_rel >= 0, "ftol_rel must be >= 0")
        need(self.size_frames >= 1, "size_frames must be >= 1")
        need(self.seed_every >= 0 and self.seed_steps >= 2, "need seed_every >= 0, seed_steps >= 2")
        bad = [c for c in self.seed_chains if c not in CHAINS]
        need(not bad, f"seed_chains {bad} not among {list(CHAINS)}")
        self.pinch_thresholds.validate(f"{source}: pinch_thresholds")


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def load_retarget_config(path: str | Path | None = None) -> RetargetConfig:
    """The packaged default (``configs/retarget/default.yaml``) or the given YAML file."""
    return RetargetConfig.from_yaml(default_config_path() if path is None else path)


def palm_keypoints(kp: np.ndarray, hand: str = "right") -> np.ndarray:
    """Keypoints (21, 3) in the human palm frame; same frame as ``palm_frame.to_palm``.

    A lean single-frame version (the shared one is batched; this is on the per-frame path).
    """
    (w0, w1, w2), (i0, i1, i2), (m0, m1, m2), (p0, p1, p2) = kp[[0, 5, 9, 17]].tolist()
    z0, z1, z2 = m0 - w0, m1 - w1, m2 - w2
    n = 1.0 / math.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
    z0, z1, z2 = z0 * n, z1 * n, z2 * n
    a0, a1, a2 = i0 - p0, i1 - p1, i2 - p2
    d = a0 * z0 + a1 * z1 + a2 * z2
    y0, y1, y2 = a0 - d * z0, a1 - d * z1, a2 - d * z2
    n = 1.0 / math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    y0, y1, y2 = y0 * n, y1 * n, y2 * n
    sx = -1.0 if hand == "left" else 1.0
    x0, x1, x2 = sx * (y1 * z2 - y2 * z1), sx * (y2 * z0 - y0 * z2), sx * (y0 * z1 - y1 * z0)
    rot = np.array([[x0, y0, z0], [x1, y1, z1], [x2, y2, z2]])
    return (kp - kp[0]) @ rot


class LeanChain:
    """FK of one 4-DoF chain for one configuration in plain floats, millimetres.

    The constants are :class:`ChainKinematics`'s (frames F0..F4, same conventions). With the
    columns ``c0, c1, c2`` of a frame's rotation, one DH row ``Rz(th) Tz(d) Tx(a) Rx(alpha)``
    gives ``u0 = c c0 + s c1``, ``u1 = c c1 - s c0`` and the next frame
    ``(u0, ca u1 + sa c2, ca c2 - sa u1)`` at ``o + a u0 + d c2``; rows with alpha = 0 or
    +-90 deg (all of this hand's) skip the multiplications by 0 and 1.
    """

    def __init__(self, chain: ChainKinematics):
        base = chain.base
        self.r0 = tuple(float(v) for v in base[:3, :3].T.ravel())  # columns c0, c1, c2
        self.o0 = tuple(MM * float(v) for v in base[:3, 3])
        self.joints = []
        for k in range(4):
            const = chain.consts[k]
            ca, sa = float(const[1, 1]), float(const[2, 1])
            a, d = MM * float(const[0, 3]), MM * float(const[2, 3])
            kind = 0 if abs(sa) < 1e-12 and abs(ca - 1) < 1e-12 else 1 if abs(ca) < 1e-12 else 2
            if kind == 1:
                sa = 1.0 if sa > 0 else -1.0
            self.joints.append((float(chain.offsets[k]), float(chain.signs[k]), kind, ca, sa, a, d))

    def fk(self, q: Sequence[float]) -> tuple[list[tuple[float, float, float]], list[tuple]]:
        """Origins of F0..F4 (mm) and the signed joint axes of q2..q5, in the palm frame."""
        x0, x1, x2, y0, y1, y2, z0, z1, z2 = self.r0
        ox, oy, oz = self.o0
        origins = [(ox, oy, oz)]
        axes = []
        cos, sin = math.cos, math.sin
        for (off, sg, kind, ca, sa, a, d), qk in zip(self.joints, q, strict=True):
            axes.append((sg * z0, sg * z1, sg * z2))
            th = off + sg * qk
            c, s = cos(th), sin(th)
            u0, u1, u2 = c * x0 + s * y0, c * x1 + s * y1, c * x2 + s * y2
            v0, v1, v2 = c * y0 - s * x0, c * y1 - s * x1, c * y2 - s * x2
            if a:
                ox, oy, oz = ox + a * u0, oy + a * u1, oz + a * u2
            if d:
                ox, oy, oz = ox + d * z0, oy + d * z1, oz + d * z2
            origins.append((ox, oy, oz))
            x0, x1, x2 = u0, u1, u2
            if kind == 0:
                y0, y1, y2 = v0, v1, v2
            elif kind == 1:
                y0, y1, y2, z0, z1, z2 = sa * z0, sa * z1, sa * z2, -sa * v0, -sa * v1, -sa * v2
            else:
                y0, y1, y2, z0, z1, z2 = (
                    ca * v0 + sa * z0,
                    ca * v1 + sa * z1,
                    ca * v2 + sa * z2,
                    ca * z0 - sa * v0,
                    ca * z1 - sa * v1,
                    ca * z2 - sa * v2,
                )
        return origins, axes


class Term(NamedTuple):
    """One TSV term ``weight * || target - (o(a) - o(b)) ||^2`` (mm).

    ``o(a)`` is the origin of frame ``frame_a`` of the group's chain ``slot_a``; ``slot_b`` =
    -1 is the palm origin (the wrist). Every TSV is such a difference of two points.
    """

    weight: float
    tx: float
    ty: float
    tz: float
    slot_a: int
    frame_a: int
    slot_b: int = -1
    frame_b: int = 0


def _accumulate(term: Term, kin: list, grad: list[float]) -> float:
    """Add the term's gradient into ``grad``; return its value."""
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


class GroupProblem:
    """One ``LD_SLSQP`` problem over the joints of a group of chains (4 variables each).

    SLSQP starts with an identity Hessian, so it converges in few evaluations only if the
    variables are well scaled. The solve therefore changes variables to ``x = x_0 + M y`` with
    ``M = L^-T`` for the Cholesky factor ``L`` of the Gauss-Newton Hessian at the warm start
    ``x_0`` (``H = L L^T``): the objective's Hessian in ``y`` is then close to the identity, so
    SLSQP's first step is the Gauss-Newton step, under its own line search. The joint bounds
    become the linear constraints ``lower <= x_0 + M y <= upper``.
    """

    def __init__(
        self, chains: list[LeanChain], lower: np.ndarray, upper: np.ndarray, cfg: RetargetConfig
    ):
        self.chains = chains
        self.n = n = 4 * len(chains)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.lower_list, self.upper_list = self.lower.tolist(), self.upper.tolist()
        self.cfg = cfg
        self.opt = opt = nlopt.opt(nlopt.LD_SLSQP, n)
        opt.set_exceptions_enabled(False)  # a failure is read from the result code
        opt.set_maxeval(cfg.max_evals)
        opt.set_ftol_abs(cfg.ftol_abs)
        opt.set_ftol_rel(cfg.ftol_rel)
        opt.set_xtol_abs(cfg.xtol)
        opt.set_min_objective(self._nlopt_objective)
        opt.add_inequality_mconstraint(self._nlopt_bounds, [1e-9] * (2 * n))
        self.y0 = np.zeros(n)
        self.terms: list[Term] = []
        self.beta = cfg.beta
        self.q_prev: list[float] = [0.0] * n
        self.deadline: float | None = None
        self.center = np.zeros(n)
        self.m = np.eye(n)  # x = center + m @ y
        self.m_stack = np.zeros((2 * n, n))
        self.bound_offset = np.zeros(2 * n)
        self._cache: tuple[float, list[float]] | None = None
        self.evals = 0
        self.best_f = math.inf
        self.best_x: list[float] = [0.0] * n
        self.seeded = 0  # seed attempts (statistics)
        self.seed_wait = 0  # solves left before a seed may be tried again

    def _kin(self, x: Sequence[float]) -> list:
        if self.n == 4:
            return [self.chains[0].fk(x)]
        return [c.fk(x[4 * i : 4 * i + 4]) for i, c in enumerate(self.chains)]

    def value_and_grad(self, x: Sequence[float]) -> tuple[float, list[float]]:
        """The objective (mm^2) and its exact gradient at ``x`` (radians)."""
        kin = self._kin(x)
        beta, q_prev = self.beta, self.q_prev
        grad = [2.0 * beta * (xi - pi) for xi, pi in zip(x, q_prev, strict=True)]
        f = beta * sum((xi - pi) * (xi - pi) for xi, pi in zip(x, q_prev, strict=True))
        for term in self.terms:
            f += _accumulate(term, kin, grad)
        return f, grad

    def gauss_newton(self, x: Sequence[float]) -> tuple[float, list[float], list[list[float]]]:
        """Objective, gradient and Gauss-Newton Hessian ``2 J^T W J + 2 beta I`` at ``x``."""
        n = self.n
        kin = self._kin(x)
        beta, q_prev = self.beta, self.q_prev
        grad = [2.0 * beta * (xi - pi) for xi, pi in zip(x, q_prev, strict=True)]
        f = beta * sum((xi - pi) * (xi - pi) for xi, pi in zip(x, q_prev, strict=True))
        hess = [[0.0] * n for _ in range(n)]
        for i in range(n):
            hess[i][i] = 2.0 * beta
        for term in self.terms:
            (rx, ry, rz), cols = _term_columns(term, kin)
            w = term.weight
            w2 = 2.0 * w
            f += w * (rx * rx + ry * ry + rz * rz)
            for a, (i, (jx, jy, jz)) in enumerate(cols):
                grad[i] -= w2 * (jx * rx + jy * ry + jz * rz)
                row = hess[i]
                for j, (kx, ky, kz) in cols[a:]:
                    row[j] += w2 * (jx * kx + jy * ky + jz * kz)
        for i in range(n):  # mirror the upper triangle (columns come in increasing order)
            for j in range(i):
                hess[i][j] = hess[j][i] = hess[i][j] + hess[j][i]
        return f, grad, hess

    def _nlopt_objective(self, y: np.ndarray, grad: np.ndarray) -> float:
        cache = self._cache
        if cache is not None:  # SLSQP's first evaluation is at the start: already computed
            f, g = cache
            self._cache = None
            x = self.best_x
        else:
            self.evals += 1
            x = (self.center + self.m @ y).tolist()
            f, g = self.value_and_grad(x)
            if f < self.best_f:
                self.best_f, self.best_x = f, x
            if self.deadline is not None and time.perf_counter() > self.deadline:
                self.opt.force_stop()  # the frame's time cap: keep the best point so far
        if grad.size:
            grad[:] = np.dot(g, self.m)  # d f / d y = M^T g
        return f

    def _nlopt_bounds(self, result: np.ndarray, y: np.ndarray, grad: np.ndarray) -> None:
        """``[x_0 + M y - upper; lower - x_0 - M y] <= 0``."""
        result[:] = self.m_stack @ y + self.bound_offset
        if grad.size:
            grad[:] = self.m_stack

    def solve(
        self,
        q0: Sequence[float],
        deadline: float | None = None,
        seed: Callable[[list[float]], list[float]] | None = None,
    ) -> tuple[list[float], int, bool]:
        """Minimise from the previous solution ``q0``; returns (q, evaluations, ok).

        ``deadline`` (a ``time.perf_counter()`` value) stops the solve early with the best
        point so far. ``seed(q0)`` proposes a global start, tried when the objective at ``q0``
        exceeds ``cfg.seed_above``; the better of the two starts is kept. Never returns a
        non-finite q: a failed solve returns ``q0`` (clipped to the limits).
        """
        lo, hi = self.lower_list, self.upper_list
        x0 = [a if v < a else b if v > b else v for v, a, b in zip(q0, lo, hi, strict=True)]
        self.q_prev = x0
        self.deadline = deadline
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
            else:  # the warm start is as good as the grid: do not look again for a while
                self.seed_wait = self.cfg.seed_every
        if not (math.isfinite(f) and all(map(math.isfinite, g))):
            return x0, self.evals, False
        m = _preconditioner(h)
        n = self.n
        self.m = m
        self.m_stack[:n] = m
        self.m_stack[n:] = -m
        self.center = np.array(x)
        self.bound_offset[:n] = self.center - self.upper
        self.bound_offset[n:] = self.lower - self.center
        self.best_f, self.best_x = f, x
        self._cache = (f, g)
        try:
            self.opt.optimize(self.y0)
            result = self.opt.last_optimize_result()
            if not math.isfinite(self.opt.last_optimum_value()):
                result = nlopt.FAILURE  # NaN objective: the solve is meaningless
        except Exception:  # noqa: BLE001 - any solver error falls back to the warm start
            result = nlopt.FAILURE
        self._cache = None
        xs = self.best_x  # the best evaluated point: never a line-search trial
        good = result > 0 or result in (nlopt.ROUNDOFF_LIMITED, nlopt.FORCED_STOP)
        if not good or not all(map(math.isfinite, xs)):
            return x0, self.evals, False
        return (
            [a if v < a else b if v > b else v for v, a, b in zip(xs, lo, hi, strict=True)],
            (self.evals),
            True,
        )


def _preconditioner(h: list[list[float]]) -> np.ndarray:
    """``L^-T`` for the Cholesky factor of ``h`` (diagonal scaling if ``h`` is not SPD)."""
    low = _cholesky(h)
    if low is None:  # only possible with beta = 0
        return np.diag([1.0 / math.sqrt(max(h[i][i], 1e-6)) for i in range(len(h))])
    inv = _lower_inverse(low)
    return np.array(inv).T


def _term_columns(term: Term, kin: list) -> tuple[tuple, list[tuple[int, tuple]]]:
    """Residual of one term and the non-zero columns of ``d(o(a) - o(b)) / dq``."""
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


def _cholesky(a: list[list[float]]) -> list[list[float]] | None:
    """Lower Cholesky factor of a symmetric positive definite matrix (None if it is not)."""
    n = len(a)
    low = [[0.0] * n for _ in range(n)]
    for i in range(n):
        li, ai = low[i], a[i]
        for j in range(i + 1):
            lj = low[j]
            s = ai[j]
            for k in range(j):
                s -= li[k] * lj[k]
            if i == j:
                if s <= 1e-12:
                    return None
                li[i] = math.sqrt(s)
            else:
                li[j] = s / lj[j]
    return low


def _lower_inverse(low: list[list[float]]) -> list[list[float]]:
    """Inverse of a lower-triangular matrix (forward substitution on the identity)."""
    n = len(low)
    inv = [[0.0] * n for _ in range(n)]
    for j in range(n):
        inv[j][j] = 1.0 / low[j][j]
        for i in range(j + 1, n):
            li = low[i]
            s = 0.0
            for k in range(j, i):
                s -= li[k] * inv[k][j]
            inv[i][j] = s / li[i]
    return inv


class SeedTable:
    """A grid over one chain's joint space with its weighted TSV features, for global starts.

    The features are the robot side of :meth:`Retargeter.chain_terms` times sqrt(weight), so
    ``|| features - targets ||^2 + beta || q - q_prev ||^2`` is exactly the chain's objective
    at each grid point: the lookup returns the best grid point of that very objective.
    """

    def __init__(
        self, chain: ChainKinematics, frames_b: list[int], weights: list[float], steps: int = 8
    ):
        axes = [np.linspace(lo, hi, steps) for lo, hi in zip(chain.lower, chain.upper, strict=True)]
        self.q = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 4)
        pts = MM * chain.frames(self.q)[..., :3, 3]  # (N, 5, 3)
        tip = pts[:, TIP]
        feats = []
        for fb, w in zip(frames_b, weights, strict=True):
            base = 0.0 if fb < 0 else pts[:, fb]
            feats.append(math.sqrt(w) * (tip - base))
        self.features = np.concatenate(feats, axis=1)
        self.sqrt_w = np.repeat(np.sqrt(weights), 3)

    def lookup(self, targets: np.ndarray, q_prev: np.ndarray, beta: float) -> np.ndarray:
        """The grid point minimising the chain objective for TSV ``targets`` (n_terms * 3)."""
        diff = self.features - self.sqrt_w * targets
        cost = np.einsum("ij,ij->i", diff, diff)
        if beta:
            dq = self.q - q_prev
            cost += beta * np.einsum("ij,ij->i", dq, dq)
        return self.q[int(np.argmin(cost))]


@dataclass
class RetargetInfo:
    """What the last :meth:`Retargeter.retarget` call did."""

    ms: float = 0.0  # wall-clock solve time
    cpu_ms: float = 0.0  # this thread's CPU time (robust to other processes on the core)
    evaluations: int = 0
    ok: bool = True
    detected: bool = True
    alpha: float = float("nan")
    objective: float = float("nan")  # mm^2, the eq. (1) value at the solution
    pinch: str | None = None  # the most activated pinch finger, if any
    pinch_weight: float = 0.0  # its activation in [0, 1]
    activations: dict[str, float] = field(default_factory=dict)
    failures: int = 0  # cumulative count of solves that fell back to the previous solution
    timeouts: int = 0  # cumulative count of groups skipped because the frame's time ran out


def robot_hand_size_mm(chain: ChainKinematics) -> float:
    """The human hand-size path on the robot's middle finger at q = 0: wrist, F0..F4 (mm)."""
    pts = np.concatenate([np.zeros((1, 3)), chain.frames(np.zeros(4))[:, :3, 3]])
    return MM * float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


class Retargeter:
    """Human keypoints (21, 3), any rigid frame -> robot joint angles (16,), servo-ID order."""

    def __init__(self, cfg: RetargetConfig | None = None, hand: HandConfig | None = None):
        self.cfg = cfg if cfg is not None else load_retarget_config()
        self.cfg.validate()
        self.hand = hand if hand is not None else load_hand_config()
        self.names = [c.name for c in self.hand.chains]  # servo-ID order
        missing = [n for n in CHAINS if n not in self.names]
        if missing or len(self.names) != len(CHAINS):
            raise ValueError(f"the retargeter needs exactly the chains {CHAINS}, got {self.names}")
        self.kin = {c.name: ChainKinematics(c) for c in self.hand.chains}
        self.lean = {n: LeanChain(k) for n, k in self.kin.items()}
        self.slices = {n: slice(4 * i, 4 * i + 4) for i, n in enumerate(self.names)}
        self._pos = {n: i for i, n in enumerate(self.names)}
        self.lower, self.upper = self.hand.lower, self.hand.upper
        self.robot_size_mm = robot_hand_size_mm(self.kin["middle"])
        self._problems: dict[tuple[str, ...], GroupProblem] = {}
        self._tables: dict[str, SeedTable] = {}
        self.reset()

    def _table(self, name: str) -> SeedTable:
        table = self._tables.get(name)
        if table is None:
            frames_b = [-1] + [PHALANX[p][0] for p in self.cfg.phalanx] * (
                self.cfg.phalanx_weight > 0
            )
            w = self.cfg.thumb_weight if name == "thumb" else 1.0
            weights = [w * self.cfg.palm_weight] + [w * self.cfg.phalanx_weight] * (
                len(frames_b) - 1
            )
            table = SeedTable(self.kin[name], frames_b, weights, self.cfg.seed_steps)
            self._tables[name] = table
        return table

    def _seed_fn(self, group: tuple[str, ...], terms: list[Term]):
        """Seeds for the group's seedable chains from their tables; other chains keep q0."""
        chains = [(i, n) for i, n in enumerate(group) if n in self.cfg.seed_chains]
        if not chains:
            return None

        def seed(x0: list[float]) -> list[float]:
            x = list(x0)
            for i, n in chains:
                own = [t for t in terms if t.slot_a == i and t.slot_b in (-1, i)]
                targets = np.array([(t.tx, t.ty, t.tz) for t in own]).ravel()
                q = self._table(n).lookup(targets, np.asarray(x0[4 * i : 4 * i + 4]), self.cfg.beta)
                x[4 * i : 4 * i + 4] = q.tolist()
            return x

        return seed

    # -- state --------------------------------------------------------------------------------
    def reset(self, q0: np.ndarray | None = None) -> None:
        """Forget the previous solution and the hand-size estimate (``q0`` radians)."""
        q = np.zeros(16) if q0 is None else np.asarray(q0, float)
        if q.shape != (16,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q0 must be 16 finite joint angles (radians), got {q0!r}")
        self.q = np.clip(q, self.lower, self.upper)
        self._sizes: list[float] = []
        self._size = self.cfg.human_size
        self.info = RetargetInfo()

    def calibrate(self, keypoints: np.ndarray) -> float:
        """Fix the human hand size (m) to the median over frames (T, 21, 3); returns it."""
        kp = np.asarray(keypoints, float).reshape(-1, 21, 3)
        sizes = [hand_size(k) for k in kp if np.all(np.isfinite(k))]
        if not sizes:
            raise ValueError("calibrate: no frame with finite keypoints")
        self._size = float(np.median(sizes))
        return self._size

    @property
    def joint_names(self) -> list[str]:
        return self.hand.joint_names

    @property
    def action_keys(self) -> list[str]:
        return [f"{n}.pos" for n in self.joint_names]

    def human_size(self, kp: np.ndarray | None = None) -> float:
        """The human hand size (m): fixed, or the median of the first valid frames' sizes."""
        if self._size is not None:
            return self._size
        if kp is not None:
            size = hand_size(kp)
            if math.isfinite(size) and size > 0.05:  # a real hand is > 5 cm wrist to tip
                self._sizes.append(size)
            if len(self._sizes) >= self.cfg.size_frames:
                self._size = float(np.median(self._sizes))
                return self._size
        return float(np.median(self._sizes)) if self._sizes else 0.185  # adult mean

    def alpha(self, kp: np.ndarray | None = None) -> float:
        """Human -> robot scale (dimensionless): the override or robot size / human size."""
        if self.cfg.alpha is not None:
            if kp is not None:
                self.human_size(kp)  # the pinch gates still use the human size
            return self.cfg.alpha
        return self.robot_size_mm / (MM * self.human_size(kp))

    # -- problem construction -------------------------------------------------------------------
    def _problem(self, group: tuple[str, ...]) -> GroupProblem:
        prob = self._problems.get(group)
        if prob is None:
            lo = np.concatenate([self.lower[self.slices[n]] for n in group])
            hi = np.concatenate([self.upper[self.slices[n]] for n in group])
            prob = GroupProblem([self.lean[n] for n in group], lo, hi, self.cfg)
            self._problems[group] = prob
        return prob

    def chain_terms(self, name: str, kp_mm: list, slot: int) -> list[Term]:
        """Fingertip-to-palm and fingertip-to-phalanx terms of one chain.

        ``kp_mm``: palm-frame keypoints scaled by alpha, mm, as a (21, 3) nested list.
        """
        cfg = self.cfg
        ids = HUMAN_CHAIN_KEYPOINTS[name]
        scale = cfg.thumb_weight if name == "thumb" else 1.0
        tx, ty, tz = kp_mm[ids[3]]
        terms = [Term(scale * cfg.palm_weight, tx, ty, tz, slot, TIP)]
        if cfg.phalanx_weight > 0:
            w = scale * cfg.phalanx_weight
            for ph in cfg.phalanx:
                frame, pos = PHALANX[ph]
                bx, by, bz = kp_mm[ids[pos]]
                terms.append(Term(w, tx - bx, ty - by, tz - bz, slot, TIP, slot, frame))
        return terms

    def pinch_term(self, finger: str, activation: float, kp_mm: list, slot: int) -> Term:
        """Fingertip-minus-thumb-tip toward the human vector shrunk by ``1 - activation``."""
        fx, fy, fz = kp_mm[HUMAN_CHAIN_KEYPOINTS[finger][3]]
        tx, ty, tz = kp_mm[HUMAN_CHAIN_KEYPOINTS["thumb"][3]]
        s = 1.0 - activation
        w = self.cfg.pinch_weight * activation
        return Term(w, s * (fx - tx), s * (fy - ty), s * (fz - tz), slot, TIP, 0, TIP)

    def groups(self, activations: dict[str, float]) -> list[tuple[tuple[str, ...], list[str]]]:
        """(chains of the group, its pinching fingers): the thumb group first."""
        pinched = [f for f in PINCH_FINGERS if activations.get(f, 0.0) > self.cfg.pinch_min]
        out = [(("thumb", *pinched), pinched)]
        out += [((n,), []) for n in self.names if n != "thumb" and n not in pinched]
        return out

    def group_terms(
        self, group: tuple[str, ...], pinched: list[str], kp_mm: list, act: dict[str, float]
    ) -> list[Term]:
        terms = [t for i, n in enumerate(group) for t in self.chain_terms(n, kp_mm, i)]
        terms += [self.pinch_term(f, act[f], kp_mm, group.index(f)) for f in pinched]
        return terms

    # -- main entry -------------------------------------------------------------------------------
    def retarget(self, keypoints: np.ndarray, hand: str = "right") -> np.ndarray:
        """Keypoints (21, 3) m in any rigid frame -> joint angles (16,) radians (a copy).

        Non-finite keypoints (lost tracking) return the previous solution unchanged.
        """
        kp = np.asarray(keypoints, dtype=float)
        if kp.shape != (21, 3):
            raise ValueError(f"expected keypoints of shape (21, 3), got {kp.shape}")
        if hand not in ("right", "left"):
            raise ValueError(f"hand must be 'right' or 'left', got {hand!r}")
        if np.isfinite(kp).all():
            kp = palm_keypoints(kp, hand)
        return self.retarget_palm(kp)

    def retarget_deg(self, keypoints: np.ndarray, hand: str = "right") -> np.ndarray:
        return np.degrees(self.retarget(keypoints, hand))

    def retarget_action(self, keypoints: np.ndarray, hand: str = "right") -> dict[str, float]:
        """``{"<joint>.pos": degrees}`` for all 16 joints (a LeRobot action)."""
        q = self.retarget_deg(keypoints, hand)
        return {k: float(v) for k, v in zip(self.action_keys, q, strict=True)}

    def retarget_palm(self, kp: np.ndarray) -> np.ndarray:
        """Solve for keypoints already in the palm frame (wrist origin, robot palm axes)."""
        start, cpu_start = time.perf_counter(), time.thread_time()
        kp = np.asarray(kp, dtype=float)
        if kp.shape != (21, 3):
            raise ValueError(f"expected keypoints of shape (21, 3), got {kp.shape}")
        info = RetargetInfo(failures=self.info.failures, timeouts=self.info.timeouts)
        if not np.isfinite(kp).all():
            info.detected, info.alpha = False, self.alpha()
            info.ms = (time.perf_counter() - start) * 1e3
            info.cpu_ms = (time.thread_time() - cpu_start) * 1e3
            self.info = info
            return self.q.copy()
        alpha = self.alpha(kp)
        act = self.activations(kp)
        kp_mm = ((alpha * MM) * kp).tolist()
        deadline = start + self.cfg.max_time_ms / 1e3
        q_old = self.q.tolist()
        q_new = list(q_old)
        objective = 0.0
        for group, pinched in self.groups(act):
            idx = [i for n in group for i in range(4 * self._pos[n], 4 * self._pos[n] + 4)]
            if time.perf_counter() >= deadline:
                info.timeouts += 1
                info.ok = False
                continue
            prob = self._problem(group)
            prob.terms = self.group_terms(group, pinched, kp_mm, act)
            seed = self._seed_fn(group, prob.terms)
            x, evals, ok = prob.solve([q_old[i] for i in idx], deadline, seed)
            info.evaluations += evals
            if ok:
                objective += prob.best_f
            else:
                info.failures += 1
                info.ok = False
                objective += prob.value_and_grad(x)[0]
            for i, v in zip(idx, x, strict=True):
                q_new[i] = v
        q = np.asarray(q_new)
        if not np.isfinite(q).all():  # never emit NaN
            q, info.ok = self.q.copy(), False
        self.q = q
        top = max(act, key=act.get)
        info.alpha, info.objective, info.activations = alpha, objective, act
        if act[top] > self.cfg.pinch_min:
            info.pinch, info.pinch_weight = top, act[top]
        info.ms = (time.perf_counter() - start) * 1e3
        info.cpu_ms = (time.thread_time() - cpu_start) * 1e3
        self.info = info
        return q.copy()

    def activations(self, kp_palm: np.ndarray) -> dict[str, float]:
        """Pinch activation per finger for palm-frame keypoints (all zero if pinch is off)."""
        if not self.cfg.pinch:
            return {f: 0.0 for f in PINCH_FINGERS}
        return pinch_activations(kp_palm, self.cfg.pinch_thresholds, self.human_size())

    # -- evaluation helpers ---------------------------------------------------------------------
    def objective(
        self, kp_palm: np.ndarray, q: np.ndarray, q_prev: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """The full 16-DoF eq. (1) objective (mm^2, pinch terms included) and its gradient.

        Uses the current alpha and hand size; the sum of the group problems' objectives.
        """
        kp_palm = np.asarray(kp_palm, float)
        act = self.activations(kp_palm)
        kp_mm = ((self.alpha() * MM) * kp_palm).tolist()
        q, q_prev = np.asarray(q, float), np.asarray(q_prev, float)
        total, grad = 0.0, np.zeros(16)
        for group, pinched in self.groups(act):
            prob = self._problem(group)
            prob.terms = self.group_terms(group, pinched, kp_mm, act)
            prob.q_prev = np.concatenate([q_prev[self.slices[n]] for n in group]).tolist()
            x = np.concatenate([q[self.slices[n]] for n in group])
            f, g = prob.value_and_grad(x.tolist())
            total += f
            for i, n in enumerate(group):
                grad[self.slices[n]] = g[4 * i : 4 * i + 4]
        return total, grad

    def robot_points(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Origins of frames F0..F4 of every chain, (..., 5, 3) palm frame, mm."""
        q = np.asarray(q, float)
        return {n: MM * self.kin[n].frames(q[..., self.slices[n]])[..., :3, 3] for n in self.names}


def fingertip_errors_mm(
    kp_palm: np.ndarray, q: np.ndarray, retargeter: Retargeter, alpha: float
) -> np.ndarray:
    """|| alpha v_H - v_R || of the fingertip-to-palm TSVs, mm; (..., 4) in servo-ID order.

    ``kp_palm`` (..., 21, 3) m in the palm frame, ``q`` (..., 16) radians.
    """
    pts = retargeter.robot_points(q)
    kp_palm = np.asarray(kp_palm, float)
    errs = []
    for name in retargeter.names:
        human = alpha * MM * (kp_palm[..., HUMAN_CHAIN_KEYPOINTS[name][3], :] - kp_palm[..., 0, :])
        errs.append(np.linalg.norm(human - pts[name][..., TIP, :], axis=-1))
    return np.stack(errs, axis=-1)


def thumb_gaps_mm(q: np.ndarray, retargeter: Retargeter) -> dict[str, np.ndarray]:
    """Robot thumb-tip-to-fingertip distances (mm) for index, middle, ring; q (..., 16) rad."""
    pts = retargeter.robot_points(q)
    thumb = pts["thumb"][..., TIP, :]
    return {f: np.linalg.norm(pts[f][..., TIP, :] - thumb, axis=-1) for f in PINCH_FINGERS}
