"""The design objectives: how well a hand design follows human motion, and what it costs.

Each objective is measured on human recordings (:class:`Motion`: the shared real video and
synthetic hands of varied size) retargeted to the design with the packaged retargeter:

* ``tip_error_mm``: mean || alpha v_H - v_R || of the fingertip-to-wrist vectors per chain
  (:func:`dexhand.teleop.retarget.metrics.fingertip_errors_mm`), per recording group;
* ``saturation``: share of pinch frames in which a thumb joint is within
  :data:`LIMIT_MARGIN_DEG` of a joint limit (the thumb opposes the finger only at the edge of
  its range), with the share per thumb joint; ``finger_saturation``, the same for the pinched
  finger's joints, is reported only (a human finger that hyperextends in a pinch drives the
  robot's to its -10 degree limit whatever the palm layout);
* ``pinch_closed``: share of pinch frames whose robot thumb-to-fingertip gap is below
  :data:`CLOSED_MM`, and ``open_min_gap_mm``, the smallest gap over the open-hand frames;
* ``clearance_mm``: the smallest surface distance between neighbouring chains' link capsules
  (radius of the exported model) in the open hand: q = 0 and the synthetic hands' open frames
  retargeted (the real video's "open" ranges hold the thumb in transit near their edges);
* ``workspace``: the paper's analysis on a small Monte Carlo sample (convex-hull volume and
  SLI of the finger and the thumb; they change only with the link lengths).

:func:`score` folds them into the one number the optimiser minimises (weights in
:data:`WEIGHTS`; every term is reported beside it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull

from dexhand.robots.analysis.workspace import M3_TO_CM3, sample_tips
from dexhand.robots.model.export import ModelOptions
from dexhand.robots.model.hand_config import HandConfig
from dexhand.robots.model.kinematics import ChainKinematics
from dexhand.teleop.palm_frame import to_palm
from dexhand.teleop.pinch import PINCH_FINGERS
from dexhand.teleop.retarget.config import RetargetConfig, load_retarget_config
from dexhand.teleop.retarget.metrics import fingertip_errors_mm, thumb_gaps_mm
from dexhand.teleop.retarget.retargeter import Retargeter

LIMIT_MARGIN_DEG = 5.0
CLOSED_MM = 15.0  # a pinch is closed below this thumb-to-fingertip gap (as bench_retarget)
OPEN_MM = 30.0  # the open hand keeps every gap above this
CLEARANCE_MM = 2.0  # neighbouring link capsules keep this much air in the open hand
LINK_RADIUS_MM = 1000.0 * ModelOptions().link_radius
NEIGHBOURS = (("index", "middle"), ("middle", "ring"), ("thumb", "index"))
OPEN_FRAMES_CHECKED = 40  # retargeted open frames per recording in the clearance check
# score = sum of weight * term; error terms in mm, shares in percent.
WEIGHTS = {
    "tip_error_mm": 1.0,  # mean over chains and recording groups
    "thumb_error_mm": 0.75,  # the thumb once more: the chain the palm layout decides
    # A thumb pinned at a limit in pinches is the design's failure the issue names (goal <= 10 %
    # of the video's pinch frames): at 0.15 a search traded 30 % of them for 1 mm of thumb error.
    "saturation_pct": 0.5,
    "pinch_open_pct": 0.2,  # 100 - pinch_closed, in percent
    "open_gap_shortfall_mm": 1.0,
    "clearance_shortfall_mm": 5.0,
    "sli_increase_pct": 0.5,  # over the reference's SLI, finger and thumb
}
# Recording groups in the per-group terms: the real video counts twice (it is a measured human,
# and the goals are stated on it); the synthetic hands keep the design good for other sizes.
GROUP_WEIGHTS = {"real": 2.0, "synthetic": 1.0}


@dataclass
class Motion:
    """One human recording: keypoints (T, 21, 3) m in any rigid frame, and its labelled frames."""

    name: str
    group: str  # "real" or "synthetic": errors are averaged per group
    keypoints: np.ndarray
    pinch: dict[str, np.ndarray] = field(default_factory=dict)  # finger -> frame indices
    open: np.ndarray = field(default_factory=lambda: np.zeros(0, int))


def _ranges(pairs: list[list[int]]) -> np.ndarray:
    return np.array([t for a, b in pairs for t in range(a, b + 1)], int)


def real_motion(keypoints: np.ndarray, labels: dict[str, Any], stride: int = 1) -> Motion:
    """The shared video's keypoints with its hand labels (``human_hand_video_labels.yaml``).

    ``stride`` keeps every stride-th frame (the optimiser's cheaper copy); labels follow.
    """
    kp = np.asarray(keypoints, float)
    if kp.ndim != 3 or kp.shape[1:] != (21, 3):
        raise ValueError(f"expected keypoints of shape (T, 21, 3), got {kp.shape}")
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")

    def keep(frames: np.ndarray) -> np.ndarray:
        frames = frames[(frames < len(kp)) & (frames % stride == 0)]
        return frames // stride

    pinch = {f: keep(_ranges([labels["pinches"][f]])) for f in labels["pinches"]}
    return Motion("real_video", "real", kp[::stride], pinch, keep(_ranges(labels["open"])))


def synthetic_motions(
    scales: tuple[float, ...] = (0.88, 1.0, 1.12),
    seed: int = 0,
    hold_s: float = 0.5,
    transition_s: float = 0.3,
) -> list[Motion]:
    """One synthetic human per hand-size scale, each gesture once (seeded order and camera)."""
    from dexhand.people.synthetic_hand import PINCH_FINGER, SyntheticHand

    out = []
    for i, scale in enumerate(scales):
        hand = SyntheticHand(seed=seed + i, scale=scale)
        seq = hand.sequence(hold_s=hold_s, transition_s=transition_s, noise_m=0.0005)
        labels = np.array(seq.labels)
        pinch = {f: np.flatnonzero(labels == g) for g, f in PINCH_FINGER.items()}
        name = f"synthetic_s{seed + i}_x{scale:g}"
        out.append(
            Motion(name, "synthetic", seq.keypoints, pinch, np.flatnonzero(labels == "open"))
        )
    return out


def retarget_config() -> RetargetConfig:
    """The packaged retargeter with a time cap that never binds (results do not depend on load)."""
    cfg = load_retarget_config()
    cfg.max_time_ms = 1e4
    return cfg


@dataclass
class MotionResult:
    """One recording retargeted to one design."""

    motion: Motion
    q: np.ndarray  # (T, 16) radians
    tip_error_mm: np.ndarray  # (T, 4) servo-ID chain order
    gaps_mm: dict[str, np.ndarray]
    near_limit: np.ndarray  # (T, 16) bool: within LIMIT_MARGIN_DEG of a limit
    names: list[str]  # chains, servo-ID order
    joints: list[str]


def retarget_motion(hand: HandConfig, motion: Motion, cfg: RetargetConfig) -> MotionResult:
    """Retarget ``motion`` with a fresh retargeter (hand size calibrated on the recording)."""
    rt = Retargeter(cfg, hand)
    rt.calibrate(motion.keypoints)
    q = np.array([rt.retarget(k) for k in motion.keypoints])
    err = fingertip_errors_mm(to_palm(motion.keypoints), q, rt, rt.alpha())
    margin = math.radians(LIMIT_MARGIN_DEG)
    near = (q - rt.lower < margin) | (rt.upper - q < margin)
    return MotionResult(motion, q, err, thumb_gaps_mm(q, rt), near, rt.names, rt.joint_names)


def segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """Smallest distance between segments p0-p1 and q0-q1, broadcast over (..., 3) arrays."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e = np.sum(d1 * d1, -1), np.sum(d2 * d2, -1)
    b, c, f = np.sum(d1 * d2, -1), np.sum(d1 * r, -1), np.sum(d2 * r, -1)
    denom = a * e - b * b
    safe_a, safe_e = np.maximum(a, 1e-12), np.maximum(e, 1e-12)
    s = np.where(denom > 1e-12, np.clip((b * f - c * e) / np.maximum(denom, 1e-12), 0, 1), 0.0)
    t = (b * s + f) / safe_e
    # t outside [0, 1]: clamp it and recompute s for the clamped t.
    s = np.where(
        t < 0, np.clip(-c / safe_a, 0, 1), np.where(t > 1, np.clip((b - c) / safe_a, 0, 1), s)
    )
    t = np.clip(t, 0, 1)
    diff = (p0 + s[..., None] * d1) - (q0 + t[..., None] * d2)
    return np.linalg.norm(diff, axis=-1)


def chain_points_mm(hand: HandConfig, q: np.ndarray) -> dict[str, np.ndarray]:
    """Capsule end points of every chain (..., 6, 3) mm: the base, then F0..F4 (the models')."""
    q = np.asarray(q, float)
    out = {}
    for i, chain in enumerate(hand.chains):
        frames = ChainKinematics(chain).frames(q[..., 4 * i : 4 * i + 4])[..., :3, 3]
        base = np.broadcast_to(chain.base[:3, 3], frames.shape[:-2] + (1, 3))
        out[chain.name] = 1000.0 * np.concatenate([base, frames], axis=-2)
    return out


def clearance_mm(hand: HandConfig, q: np.ndarray) -> float:
    """Smallest surface distance (mm) between neighbouring chains' capsules over poses q (N, 16)."""
    pts = chain_points_mm(hand, np.atleast_2d(q))
    best = math.inf
    for a, b in NEIGHBOURS:
        pa, pb = pts[a], pts[b]  # (N, 6, 3)
        d = segment_distance(
            pa[:, :-1, None, :], pa[:, 1:, None, :], pb[:, None, :-1, :], pb[:, None, 1:, :]
        )
        best = min(best, float(d.min()))
    return best - 2.0 * LINK_RADIUS_MM


_WORKSPACE_CACHE: dict[tuple, dict[str, float]] = {}


def workspace_summary(hand: HandConfig, samples: int, seed: int = 0) -> dict[str, float]:
    """Convex-hull volume (cm^3), L (mm) and SLI of the finger and the thumb (small sample).

    Cached per DH table and limits: a palm layout does not change a chain's workspace shape.
    """
    out: dict[str, float] = {}
    for kind in ("finger", "thumb"):
        spec = hand.representative(kind)
        key = (kind, samples, seed, spec.dh, tuple(spec.lower), tuple(spec.upper))
        if key not in _WORKSPACE_CACHE:
            pts = sample_tips(spec, samples, np.random.default_rng(seed), samples, None)
            vol = ConvexHull(pts).volume * M3_TO_CM3
            link_cm = spec.link_sum_mm / 10.0
            _WORKSPACE_CACHE[key] = {
                f"{kind}_volume_cm3": vol,
                f"{kind}_link_sum_mm": spec.link_sum_mm,
                f"{kind}_sli": link_cm / vol ** (1.0 / 3.0),
            }
        out.update(_WORKSPACE_CACHE[key])
    return out


def _share(flags: list[np.ndarray]) -> float:
    flat = np.concatenate(flags) if flags else np.zeros(0, bool)
    return float(np.mean(flat)) if flat.size else 0.0


def group_metrics(results: list[MotionResult]) -> dict[str, Any]:
    """Tip errors, saturation and pinch closure of the recordings of one group."""
    names = results[0].names
    err = np.concatenate([r.tip_error_mm for r in results])
    thumb = slice(4 * names.index("thumb"), 4 * names.index("thumb") + 4)
    sat, thumb_sat, finger_sat, closed = [], [], [], {f: [] for f in PINCH_FINGERS}
    open_gap = math.inf
    for r in results:
        for finger, frames in r.motion.pinch.items():
            if not len(frames):
                continue
            k = names.index(finger)
            sat.append(r.near_limit[frames, thumb].any(axis=1))
            finger_sat.append(r.near_limit[frames, 4 * k : 4 * k + 4].any(axis=1))
            thumb_sat.append(r.near_limit[frames, thumb])
            closed[finger].append(r.gaps_mm[finger][frames] < CLOSED_MM)
        if len(r.motion.open):
            open_gap = min(open_gap, min(float(g[r.motion.open].min()) for g in r.gaps_mm.values()))
    thumb_names = results[0].joints[thumb]
    per_joint = np.concatenate(thumb_sat).mean(0) if thumb_sat else np.zeros(4)
    return {
        "frames": int(len(err)),
        "tip_error_mm": dict(zip(names, err.mean(0).tolist(), strict=True)),
        "tip_error_mm_mean": float(err.mean()),
        "saturation": _share(sat),
        "thumb_joint_saturation": dict(zip(thumb_names, per_joint.tolist(), strict=True)),
        "finger_saturation": _share(finger_sat),
        "pinch_closed": {f: _share(v) for f, v in closed.items() if v},
        "pinch_closed_all": _share([x for v in closed.values() for x in v]),
        "open_min_gap_mm": open_gap,
    }


def evaluate(
    hand: HandConfig,
    motions: list[Motion],
    workspace_samples: int = 20_000,
    cfg: RetargetConfig | None = None,
) -> dict[str, Any]:
    """Every objective of one design on ``motions`` (see the module docstring)."""
    cfg = cfg if cfg is not None else retarget_config()
    results = [retarget_motion(hand, m, cfg) for m in motions]
    groups = sorted({m.group for m in motions})
    metrics: dict[str, Any] = {
        g: group_metrics([r for r in results if r.motion.group == g]) for g in groups
    }
    open_q = [np.zeros(len(hand.joint_names))]
    for r in results:
        if r.motion.group != "synthetic":
            continue
        frames = r.motion.open
        step = max(1, len(frames) // OPEN_FRAMES_CHECKED)
        open_q += list(r.q[frames[::step]])
    metrics["clearance_mm"] = clearance_mm(hand, np.array(open_q))
    metrics["clearance_rest_mm"] = clearance_mm(hand, open_q[0])
    metrics["workspace"] = workspace_summary(hand, workspace_samples)
    return metrics


def score(metrics: dict[str, Any], reference: dict[str, Any] | None = None) -> dict[str, float]:
    """The weighted terms of the optimiser's objective and their sum (``total``); lower is better.

    ``reference``: the default design's metrics, against which an SLI increase is penalised.
    """
    groups = [g for g in ("real", "synthetic") if g in metrics]
    if not groups:
        raise ValueError("metrics hold no recording group ('real' or 'synthetic')")
    w = np.array([GROUP_WEIGHTS[g] for g in groups])

    def mean(key: str, sub: str | None = None) -> float:
        values = [metrics[g][key] if sub is None else metrics[g][key][sub] for g in groups]
        return float(np.average(values, weights=w))

    terms = {
        "tip_error_mm": mean("tip_error_mm_mean"),
        "thumb_error_mm": mean("tip_error_mm", "thumb"),
        "saturation_pct": 100.0 * mean("saturation"),
        "pinch_open_pct": 100.0 * (1.0 - mean("pinch_closed_all")),
        "open_gap_shortfall_mm": max(
            0.0, OPEN_MM - min(metrics[g]["open_min_gap_mm"] for g in groups)
        ),
        "clearance_shortfall_mm": max(0.0, CLEARANCE_MM - metrics["clearance_mm"]),
        "sli_increase_pct": 0.0,
    }
    if reference is not None:
        ws, ref = metrics["workspace"], reference["workspace"]
        terms["sli_increase_pct"] = sum(
            max(0.0, 100.0 * (ws[f"{k}_sli"] / ref[f"{k}_sli"] - 1.0)) for k in ("finger", "thumb")
        )
    out = {k: WEIGHTS[k] * v for k, v in terms.items()}
    out["total"] = float(sum(out.values()))
    return out
