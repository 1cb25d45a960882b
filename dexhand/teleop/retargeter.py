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

Speed (about 0.4 ms per frame on an idle core; see benchmarks/bench_retarget.py): most solves
take two evaluations, the Gauss-Newton one at the warm start and SLSQP's first step. A solve
ends as soon as the Gauss-Newton model predicts less than ``stop_decrease`` still to gain, and
a warm start predicted to gain less than ``skip_decrease`` is kept without calling NLopt. Only
the joint limits near the start or the first step are given to NLopt as constraints (a solve
that ends beyond a left-out one is repeated with all of them); a finger solve near the last
one's start reuses its Hessian; the FK of the last solution is reused as the next warm start's;
and the one-chain problems (:class:`FingerProblem`) are unrolled.
"""

from __future__ import annotations

import math
import time
from array import array
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from math import sumprod
from operator import sub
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
BOUND_TOL = 1e-8  # radians: a joint this close to a limit counts as on it
# Radians: a solve gives NLopt only the limits this close to its start or to the Gauss-Newton
# step from it (the others cannot bind: each constraint costs SLSQP time). A solve that ends
# beyond a left-out limit is repeated with all of them.
LIMIT_MARGIN = 0.05
# Radians: a finger solve whose start is this close to where the last one computed its
# Gauss-Newton Hessian reuses that Hessian (and its preconditioner) instead of a new one.
REUSE_STEP = 0.05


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
    stop_decrease: float = 0.5  # mm^2: done when the Gauss-Newton model predicts less (0: off)
    skip_decrease: float = 1.0  # mm^2: keep the warm start when it predicts less than this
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
        for name in ("stop_decrease", "skip_decrease"):
            v = getattr(self, name)
            need(_finite(v) and v >= 0, f"{name} must be a number >= 0, got {v!r}")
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


def palm_keypoints(kp: np.ndarray, hand: str = "right", scale: float = 1.0) -> np.ndarray:
    """Keypoints (21, 3) in the human palm frame; same frame as ``palm_frame.to_palm``.

    A lean single-frame version (the shared one is batched; this is on the per-frame path);
    ``scale`` multiplies the result (folded into the rotation).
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
    if scale != 1.0:
        rot *= scale
    return (kp - kp[0]) @ rot


class LeanChain:
    """FK of one 4-DoF chain for one configuration in plain floats, millimetres.

    The constants are :class:`ChainKinematics`'s (frames F0..F4, same conventions). With the
    columns ``c0, c1, c2`` of a frame's rotation, one DH row ``Rz(th) Tz(d) Tx(a) Rx(alpha)``
    gives ``u0 = c c0 + s c1``, ``u1 = c c1 - s c0`` and the next frame
    ``(u0, ca u1 + sa c2, ca c2 - sa u1)`` at ``o + a u0 + d c2``; rows with alpha = 0 or
    +-90 deg (all of this hand's) skip the multiplications by 0 and 1, and the last row only
    moves the tip.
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
        joints = self.joints
        for k in range(3):
            off, sg, kind, ca, sa, a, d = joints[k]
            th = off + sg * q[k]
            c, s = cos(th), sin(th)
            axes.append((z0, z1, z2) if sg > 0 else (-z0, -z1, -z2))
            u0, u1, u2 = c * x0 + s * y0, c * x1 + s * y1, c * x2 + s * y2
            v0, v1, v2 = c * y0 - s * x0, c * y1 - s * x1, c * y2 - s * x2
            ox, oy, oz = ox + a * u0 + d * z0, oy + a * u1 + d * z1, oz + a * u2 + d * z2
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
        off, sg, _, _, _, a, d = joints[3]  # the last joint: only the tip's origin is needed
        th = off + sg * q[3]
        c, s = cos(th), sin(th)
        axes.append((z0, z1, z2) if sg > 0 else (-z0, -z1, -z2))
        origins.append(
            (
                ox + a * (c * x0 + s * y0) + d * z0,
                oy + a * (c * x1 + s * y1) + d * z1,
                oz + a * (c * x2 + s * y2) + d * z2,
            )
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


def _chain_eval(
    kin: tuple[list, list], terms: list[Term], hessian: bool
) -> tuple[float, list[float], tuple[float, ...]]:
    """The TSV terms of a one-chain group, unrolled: value, gradient and (if ``hessian``)
    the upper triangle ``(h00, h01, h02, h03, h11, h12, h13, h22, h23, h33)`` of the
    Gauss-Newton Hessian ``2 sum_i w_i J_i^T J_i``.

    The same numbers as :func:`_accumulate` / :func:`_term_columns` (which serve the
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
    more than the arithmetic. :class:`FingerProblem` is the unrolled one-chain case.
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
        f = self.beta * sumprod(d, d)
        grad = [b2 * v for v in d]
        for term in self.terms:
            f += _accumulate(term, kin, grad)
        return f, grad

    def gauss_newton(self, x: Sequence[float]) -> tuple[float, list[float], list[list[float]]]:
        """Objective, gradient and Gauss-Newton Hessian ``2 J^T W J + 2 beta I`` at ``x``."""
        n = self.n
        kin = self._kin(x)
        d = list(map(sub, x, self.q_prev))
        b2 = 2.0 * self.beta
        f = self.beta * sumprod(d, d)
        grad = [b2 * v for v in d]
        hess = [[0.0] * n for _ in range(n)]
        for i in range(n):
            hess[i][i] = b2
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
        low = _cholesky(h)
        if low is not None:
            inv = _lower_inverse(low)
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
        low = _cholesky([[h[i][j] for j in free] for i in free])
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
    ) -> tuple[list[float], int, bool]:
        """Minimise from the previous solution ``q0``; returns (q, evaluations, ok).

        ``deadline`` (a ``time.perf_counter()`` value) stops the solve early with the best
        point so far. ``seed(q0)`` proposes a global start, tried when the objective at ``q0``
        exceeds ``cfg.seed_above``; the better of the two starts is kept. Never returns a
        non-finite q: a failed solve returns ``q0`` (clipped to the limits).
        """
        lo, hi = self.lower_list, self.upper_list
        x0 = self._clip(q0)
        self.q_prev = x0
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


class FingerProblem(GroupProblem):
    """A one-chain group (4 variables: every finger, and the thumb when it pinches nothing).

    The same problem as :class:`GroupProblem` with the hot paths unrolled: the objective via
    :func:`_chain_eval`, ``M`` kept as its 10 upper-triangle entries ``m_ij`` (``M = L^-T`` is
    upper triangular), and ``x_0 + M y`` / ``M^T g`` written out. These run for every
    evaluation of most solves, so they are worth the repetition.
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

    def value_and_grad(self, x: Sequence[float]) -> tuple[float, list[float]]:
        kin = self._kin(x)
        q0, q1, q2, q3 = self.q_prev
        d0, d1, d2, d3 = x[0] - q0, x[1] - q1, x[2] - q2, x[3] - q3
        beta = self.beta
        b2 = 2.0 * beta
        ft, (g0, g1, g2, g3), _ = _chain_eval(kin[0], self.terms, False)
        f = beta * (d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3) + ft
        return f, [b2 * d0 + g0, b2 * d1 + g1, b2 * d2 + g2, b2 * d3 + g3]

    def gauss_newton(self, x: Sequence[float]) -> tuple[float, list[float], list[list[float]]]:
        kin = self._kin(x)
        q0, q1, q2, q3 = self.q_prev
        d0, d1, d2, d3 = x[0] - q0, x[1] - q1, x[2] - q2, x[3] - q3
        beta = self.beta
        b2 = 2.0 * beta
        ft, (g0, g1, g2, g3), h = _chain_eval(kin[0], self.terms, True)
        h00, h01, h02, h03, h11, h12, h13, h22, h23, h33 = h
        f = beta * (d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3) + ft
        hess = [
            [h00 + b2, h01, h02, h03],
            [h01, h11 + b2, h12, h13],
            [h02, h12, h22 + b2, h23],
            [h03, h13, h23, h33 + b2],
        ]
        return f, [b2 * d0 + g0, b2 * d1 + g1, b2 * d2 + g2, b2 * d3 + g3], hess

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
        tri = _inverse_cholesky4(h)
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


def _inverse_cholesky4(h: list[list[float]]) -> tuple[float, ...] | None:
    """``M = L^-T`` for the Cholesky factor ``L`` of a 4x4 SPD matrix, unrolled: its upper
    triangle ``(m00, m01, m02, m03, m11, m12, m13, m22, m23, m33)`` (None if not SPD).

    The same numbers as :func:`_lower_inverse` of :func:`_cholesky`, without the loops: this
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
        for j in range(i):
            lj = low[j]
            li[j] = (ai[j] - sumprod(li[:j], lj[:j])) / lj[j]
        s = ai[i] - sumprod(li[:i], li[:i])
        if s <= 1e-12:
            return None
        li[i] = math.sqrt(s)
    return low


def _lower_inverse(low: list[list[float]]) -> list[list[float]]:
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


class SeedTable:
    """A grid over one chain's joint space with its weighted TSV features, for global starts.

    The features are the robot side of :meth:`Retargeter.chain_terms` times sqrt(weight), so
    ``|| features - targets ||^2 + beta || q - q_prev ||^2`` is exactly the chain's objective
    at each grid point: the lookup returns the best grid point of that very objective. It is
    computed as one matrix-vector product, ``const - 2 [F, beta Q] [t; q_prev]`` plus the
    grid points' squared norms (the terms constant over the grid are dropped).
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
        self._fq = np.ascontiguousarray(np.concatenate([self.features, self.q], axis=1))
        self._f_norm = np.einsum("ij,ij->i", self.features, self.features)
        self._q_norm = np.einsum("ij,ij->i", self.q, self.q)
        self._beta: float | None = None
        self._norm = self._f_norm

    def lookup(self, targets: np.ndarray, q_prev: np.ndarray, beta: float) -> np.ndarray:
        """The grid point minimising the chain objective for TSV ``targets`` (n_terms * 3)."""
        if beta != self._beta:
            self._beta, self._norm = beta, self._f_norm + beta * self._q_norm
        v = np.concatenate([self.sqrt_w * targets, beta * np.asarray(q_prev, float)])
        cost = self._norm - 2.0 * (self._fq @ v)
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
        self._recipes = {n: self._recipe(n) for n in CHAINS}  # the TSV terms' fixed parts
        self._problems: dict[tuple[str, ...], GroupProblem] = {}
        self._group_data: dict[tuple[str, ...], tuple[GroupProblem, list[int], Any]] = {}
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

    def _seed_fn(self, group: tuple[str, ...], prob: GroupProblem):
        """Seeds for the group's seedable chains from their tables; other chains keep q0.

        The seed reads the problem's current terms when called (so one closure per group).
        """
        chains = [(i, n) for i, n in enumerate(group) if n in self.cfg.seed_chains]
        if not chains:
            return None

        def seed(x0: list[float]) -> list[float]:
            x = list(x0)
            for i, n in chains:
                own = [t for t in prob.terms if t.slot_a == i and t.slot_b in (-1, i)]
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
            if len(group) == 1:
                prob = FingerProblem(self.lean[group[0]], lo, hi, self.cfg)
            else:
                prob = GroupProblem([self.lean[n] for n in group], lo, hi, self.cfg)
            self._problems[group] = prob
            idx = [i for n in group for i in range(4 * self._pos[n], 4 * self._pos[n] + 4)]
            self._group_data[group] = (prob, idx, self._seed_fn(group, prob))
        return prob

    def chain_terms(self, name: str, kp_mm: list, slot: int) -> list[Term]:
        """Fingertip-to-palm and fingertip-to-phalanx terms of one chain.

        ``kp_mm``: palm-frame keypoints scaled by alpha, mm, as a (21, 3) nested list.
        """
        tip, w_palm, phalanx = self._recipes[name]
        tx, ty, tz = kp_mm[tip]
        terms = [Term(w_palm, tx, ty, tz, slot, TIP)]
        for w, base, frame in phalanx:
            bx, by, bz = kp_mm[base]
            terms.append(Term(w, tx - bx, ty - by, tz - bz, slot, TIP, slot, frame))
        return terms

    def _recipe(self, name: str) -> tuple[int, float, list[tuple[float, int, int]]]:
        """(tip keypoint, palm weight, [(weight, base keypoint, robot frame)]) of a chain."""
        cfg = self.cfg
        ids = HUMAN_CHAIN_KEYPOINTS[name]
        scale = cfg.thumb_weight if name == "thumb" else 1.0
        phalanx = []
        if cfg.phalanx_weight > 0:
            for ph in cfg.phalanx:
                frame, pos = PHALANX[ph]
                phalanx.append((scale * cfg.phalanx_weight, ids[pos], frame))
        return ids[3], scale * cfg.palm_weight, phalanx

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
        return self._retarget(kp, hand)

    def retarget_deg(self, keypoints: np.ndarray, hand: str = "right") -> np.ndarray:
        return np.degrees(self.retarget(keypoints, hand))

    def retarget_action(self, keypoints: np.ndarray, hand: str = "right") -> dict[str, float]:
        """``{"<joint>.pos": degrees}`` for all 16 joints (a LeRobot action)."""
        q = self.retarget_deg(keypoints, hand)
        return {k: float(v) for k, v in zip(self.action_keys, q, strict=True)}

    def retarget_palm(self, kp: np.ndarray) -> np.ndarray:
        """Solve for keypoints already in the palm frame (wrist origin, robot palm axes)."""
        kp = np.asarray(kp, dtype=float)
        if kp.shape != (21, 3):
            raise ValueError(f"expected keypoints of shape (21, 3), got {kp.shape}")
        return self._retarget(kp, None)

    def _retarget(self, kp: np.ndarray, hand: str | None) -> np.ndarray:
        """One frame: ``kp`` (21, 3) m, in the palm frame if ``hand`` is None."""
        start, cpu_start = time.perf_counter(), time.thread_time()
        info = RetargetInfo(failures=self.info.failures, timeouts=self.info.timeouts)
        if not math.isfinite(kp.sum()):  # any NaN or inf (an inf sum is not finite either)
            info.detected, info.alpha = False, self.alpha()
            info.ms = (time.perf_counter() - start) * 1e3
            info.cpu_ms = (time.thread_time() - cpu_start) * 1e3
            self.info = info
            return self.q.copy()
        alpha = self.alpha(kp)  # the hand size is invariant to rigid motions and mirroring
        scale = alpha * MM
        if hand is not None:
            kp_mm = palm_keypoints(kp, hand, scale).tolist()
        else:
            kp_mm = (scale * kp).tolist()
        if self.cfg.pinch:  # distances over the hand size: the mm keypoints serve as well
            act = pinch_activations(kp_mm, self.cfg.pinch_thresholds, scale * self.human_size())
        else:
            act = dict.fromkeys(PINCH_FINGERS, 0.0)
        deadline = start + self.cfg.max_time_ms / 1e3
        q_old = self.q.tolist()
        q_new = list(q_old)
        objective = 0.0
        for group, pinched in self.groups(act):
            if time.perf_counter() >= deadline:
                info.timeouts += 1
                info.ok = False
                continue
            data = self._group_data.get(group)
            if data is None:
                self._problem(group)
                data = self._group_data[group]
            prob, idx, seed = data
            prob.terms = self.group_terms(group, pinched, kp_mm, act)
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
        if all(map(math.isfinite, q_new)):  # never emit NaN
            self.q = np.array(q_new)
        else:
            info.ok = False
        top = max(act, key=act.get)
        info.alpha, info.objective, info.activations = alpha, objective, act
        if act[top] > self.cfg.pinch_min:
            info.pinch, info.pinch_weight = top, act[top]
        info.ms = (time.perf_counter() - start) * 1e3
        info.cpu_ms = (time.thread_time() - cpu_start) * 1e3
        self.info = info
        return self.q.copy()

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
