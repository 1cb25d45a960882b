"""The :class:`Retargeter`: human hand keypoints to robot joint angles (paper eq. (1)).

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
DoF). The package's modules, one job each:

- :mod:`.config`: :class:`RetargetConfig` and its YAML presets;
- :mod:`.terms`: the TSV terms of a frame and their evaluation;
- :mod:`.solver`: one group's NLopt ``LD_SLSQP`` solve (analytic gradient, warm start from the
  previous frame, variables preconditioned by the Gauss-Newton Hessian there);
- :mod:`.finger`: the one-chain groups unrolled (the one fast path; why: its docstring);
- :mod:`.curl`: the grasp-depth mapping (a deep curl's targets follow the person's joint
  angles, where a scaled human finger cannot reach the robot's curl);
- :mod:`.postures`: a held pinch takes the robot's own pinch shape (pads facing);
- :mod:`.input_checks`: a sequence's detected hand and chirality, before it drives the hand;
- :mod:`.seeds`: coarse grids of each chain's joint space, a restart when the warm start is
  poor;
- this module: the facade (hand size and alpha, pinch activations, the groups of a frame);
- :mod:`.metrics`: fingertip errors and thumb gaps for benchmarks and tests.

The FK is :class:`dexhand.robots.model.kinematics.LeanChain` (one configuration in plain floats)
and the palm frame :func:`dexhand.teleop.palm_frame.to_palm`.

Speed (about 0.4 ms per frame on an idle core; see benchmarks/bench_retarget.py): most solves
take two evaluations, the Gauss-Newton one at the warm start and SLSQP's first step. A solve
ends as soon as the Gauss-Newton model predicts less than ``stop_decrease`` still to gain, and
a warm start predicted to gain less than ``skip_decrease`` is kept without calling NLopt. Only
the joint limits near the start or the first step are given to NLopt as constraints (a solve
that ends beyond a left-out one is repeated with all of them); a finger solve near the last
one's start reuses its Hessian; the FK of the last solution is reused as the next warm start's.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dexhand.robots.model.hand_config import HandConfig, load_hand_config
from dexhand.robots.model.kinematics import ChainKinematics, LeanChain
from dexhand.teleop.hand_pose import check_hand
from dexhand.teleop.palm_frame import CURL_POINTS, to_palm
from dexhand.teleop.pinch import PINCH_FINGERS, hand_size, pinch_activations
from dexhand.teleop.retarget.config import CHAINS, RetargetConfig, load_retarget_config
from dexhand.teleop.retarget.curl import CURL_FINGERS, CurlMap
from dexhand.teleop.retarget.finger import FingerProblem
from dexhand.teleop.retarget.input_checks import (  # noqa: F401 - the facade's names
    CHIRALITY_SHARE,
    CHIRALITY_WINDOW,
    ChiralityError,
    HandInputError,
    check_keypoints,
)
from dexhand.teleop.retarget.posture_table import table_fits
from dexhand.teleop.retarget.postures import PinchPostures
from dexhand.teleop.retarget.seeds import Seeder
from dexhand.teleop.retarget.solver import GroupProblem
from dexhand.teleop.retarget.terms import MM, TermBuilder, anchor_pinches, anchor_places

logger = logging.getLogger(__name__)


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
    restarts: int = 0  # cumulative count of pinch solves tried again from the open hand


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
        self.lean = {n: LeanChain(k, MM) for n, k in self.kin.items()}
        self.slices = {n: slice(4 * i, 4 * i + 4) for i, n in enumerate(self.names)}
        self._pos = {n: i for i, n in enumerate(self.names)}
        self.lower, self.upper = self.hand.lower, self.hand.upper
        self.robot_size_mm = robot_hand_size_mm(self.kin["middle"])
        self.builder = TermBuilder(self.cfg, self.names)  # the frame's TSV terms
        self.anchors = anchor_places(self.cfg, self.robot_size_mm)  # pinch anchors, mm
        self.curl = self._curl_map()  # the grasp-depth mapping, or None
        self.postures = self._postures()  # the robot's pinch shapes, or None
        self.seeds = Seeder(self.cfg, self.kin)
        self._problems: dict[tuple[str, ...], GroupProblem] = {}
        self._group_data: dict[tuple[str, ...], tuple[GroupProblem, list[int], Any]] = {}
        self.reset()

    def _curl_map(self) -> CurlMap | None:
        follow = self.cfg.curl_follow_deg
        if follow is None:
            return None
        lo = {f: self.lower[self.slices[f]] for f in CURL_FINGERS}
        hi = {f: self.upper[self.slices[f]] for f in CURL_FINGERS}
        chains = {f: self.lean[f] for f in CURL_FINGERS}
        th = self.cfg.pinch_thresholds
        return CurlMap(follow, self.cfg.curl_abd_gain, chains, lo, hi, (th.close, th.open))

    def _postures(self) -> PinchPostures | None:
        if self.cfg.pinch_postures is None or not self.anchors:
            return None
        if not table_fits(self.cfg.pinch_postures, self.lean):
            logger.info("pinch postures %s are for another hand: not used", self.cfg.pinch_postures)
            return None
        usual = {f: usual for f, (_, usual) in self.anchors.items()}
        gain, floor = self.cfg.pinch_anchor_gain, self.cfg.pinch_min
        return PinchPostures(self.cfg.pinch_postures, usual, self.lean, gain, floor)

    # -- state --------------------------------------------------------------------------------
    def reset(self, q0: np.ndarray | None = None) -> None:
        """Forget the previous solution and the hand-size estimate (``q0`` radians)."""
        n = len(self.hand.joint_names)
        q = np.zeros(n) if q0 is None else np.asarray(q0, float)
        if q.shape != (n,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q0 must be {n} finite joint angles (radians), got {q0!r}")
        self.q = np.clip(q, self.lower, self.upper)
        self._sizes: list[float] = []
        self._size = self.cfg.human_size
        self.info = RetargetInfo()
        self._votes = [0, 0]  # detected frames whose digits curl in front of / behind the palm
        self.chirality_suspect = False  # set once the votes say the other hand
        for prob in self._problems.values():  # a new person starts as on a new retargeter
            prob.forget()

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
            self._group_data[group] = (prob, idx, self.seeds.seed_fn(group, prob))
        return prob

    # -- main entry -------------------------------------------------------------------------------
    def retarget(self, keypoints: np.ndarray, hand: str = "right") -> np.ndarray:
        """Keypoints (21, 3) m in any rigid frame -> joint angles (16,) radians (a copy).

        Non-finite keypoints (lost tracking) return the previous solution unchanged.
        """
        kp = np.asarray(keypoints, dtype=float)
        if kp.shape != (21, 3):
            raise ValueError(f"expected keypoints of shape (21, 3), got {kp.shape}")
        check_hand(hand)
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
        info = RetargetInfo(
            failures=self.info.failures, timeouts=self.info.timeouts, restarts=self.info.restarts
        )
        if not math.isfinite(kp.sum()):  # any NaN or inf (an inf sum is not finite either)
            info.detected, info.alpha = False, self.alpha()
            info.ms = (time.perf_counter() - start) * 1e3
            info.cpu_ms = (time.thread_time() - cpu_start) * 1e3
            self.info = info
            return self.q.copy()
        alpha = self.alpha(kp)  # the hand size is invariant to rigid motions and mirroring
        scale = alpha * MM
        if hand is not None:
            kp_mm = to_palm(kp, hand, scale).tolist()
            self._vote_chirality(kp_mm, hand)
        else:
            kp_mm = (scale * kp).tolist()
        if self.cfg.pinch:  # distances over the hand size: the mm keypoints serve as well
            act = pinch_activations(kp_mm, self.cfg.pinch_thresholds, scale * self.human_size())
        else:
            act = dict.fromkeys(PINCH_FINGERS, 0.0)
        if self.curl is not None:
            kp_mm = self.curl.apply(kp_mm, act, scale * self.human_size())
        holds: dict[str, float] = {}  # the pinch postures' DIP holds
        term_act = act  # the pinch terms' activations (a held posture takes over)
        if self.anchors:
            gain, floor = self.cfg.pinch_anchor_gain, self.cfg.pinch_min
            person = kp_mm
            kp_mm = anchor_pinches(kp_mm, act, self.anchors, gain, floor)
            if self.postures is not None:
                kp_mm, holds, term_act = self.postures.apply(person, kp_mm, act)
        deadline = start + self.cfg.max_time_ms / 1e3
        q_old = self.q.tolist()
        q_new = list(q_old)
        objective = 0.0
        for group, pinched in self.builder.groups(act):
            if time.perf_counter() >= deadline:
                info.timeouts += 1
                info.ok = False
                continue
            data = self._group_data.get(group)
            if data is None:
                self._problem(group)
                data = self._group_data[group]
            prob, idx, seed = data
            prob.terms = self.builder.group_terms(group, pinched, kp_mm, term_act, holds)
            x, evals, ok = prob.solve([q_old[i] for i in idx], deadline, seed)
            if pinched and ok and prob.best_f > self.cfg.restart_above:
                x, evals, ok = self._restart(prob, idx, q_old, deadline, x, evals)
                info.restarts += 1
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

    @staticmethod
    def _restart(
        prob: GroupProblem, idx: list[int], q_old: list[float], deadline: float,
        x: list[float], evals: int,
    ) -> tuple[list[float], int, bool]:  # fmt: skip
        """Solve a pinch group again from the open hand (q = 0) and keep the better result.

        Why: a warm start from a pose far from the pinch (another person's hand, a re-acquired
        hand) can hold the thumb and the finger in a local minimum short of the contact (a
        ring gap stuck at 35 mm on real photos, where a solve from the open hand closes it to
        about 1 mm). Only a clearly poor objective triggers it (``cfg.restart_above``), so a
        held pinch never switches between equally good solutions."""
        first_f, first_x = prob.best_f, x
        x2, evals2, ok2 = prob.solve([q_old[i] for i in idx], deadline, None, [0.0] * len(idx))
        if ok2 and prob.best_f < first_f:
            return x2, evals + evals2, True
        prob.best_f = first_f
        return first_x, evals + evals2, True

    def _vote_chirality(self, kp_palm: list, hand: str) -> None:
        """Live check of ``hand``: warn once when most frames look like the other hand."""
        if self.chirality_suspect or sum(self._votes) >= CHIRALITY_WINDOW:
            return
        behind = sum(kp_palm[i][0] for i in CURL_POINTS) < 0.0
        self._votes[behind] += 1
        if sum(self._votes) == CHIRALITY_WINDOW and self._votes[1] >= (
            CHIRALITY_SHARE * CHIRALITY_WINDOW
        ):
            self.chirality_suspect = True
            other = "left" if hand == "right" else "right"
            logger.warning(
                "the tracked hand looks like a %s hand in %d of the first %d frames, but the "
                "hand is %r: the angles are wrong; use hand=%r",
                other, self._votes[1], CHIRALITY_WINDOW, hand, other,
            )  # fmt: skip

    def activations(self, kp_palm: np.ndarray) -> dict[str, float]:
        """Pinch activation per finger for palm-frame keypoints (all zero if pinch is off)."""
        if not self.cfg.pinch:
            return {f: 0.0 for f in PINCH_FINGERS}
        return pinch_activations(kp_palm, self.cfg.pinch_thresholds, self.human_size())

    def robot_points(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Origins of frames F0..F4 of every chain, (..., 5, 3) palm frame, mm."""
        q = np.asarray(q, float)
        return {n: MM * self.kin[n].frames(q[..., self.slices[n]])[..., :3, 3] for n in self.names}
