"""Retargeter settings (:class:`RetargetConfig`) and their YAML presets.

Lengths are in mm of the robot hand, angles in radians. The packaged preset is
``configs/retarget/default.yaml``; a YAML file holds the settings at its top level or under
``retargeter:``. Unknown or invalid settings raise ``ValueError`` naming the file.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from dexhand.teleop.pinch import PinchThresholds

# The robot chains the retargeter drives (the hand config must have exactly these).
CHAINS = ("index", "middle", "ring", "thumb")
# Fingertip-to-phalanx TSVs: name -> (robot frame of ChainKinematics.frames, position in the
# digit's keypoint tuple, keypoints.DIGIT_KEYPOINTS). F0 is the chain base (finger MCP / thumb
# CMC), F2 the q4 axis (finger PIP / thumb MCP), F3 the q5 axis (finger DIP / thumb IP).
PHALANX: dict[str, tuple[int, int]] = {"mcp": (0, 0), "pip": (2, 1), "dip": (3, 2)}


def default_config_path() -> Path:
    return Path(str(resources.files("dexhand.configs") / "retarget" / "default.yaml"))


@dataclass(frozen=True)
class PinchAnchor:
    """Where the robot pinches with one finger, and where a person does (see pinch_anchors)."""

    robot_mm: tuple[float, float, float]  # the robot's pinch place, palm frame, mm
    human: tuple[float, float, float]  # a person's pinch midpoint, palm frame, hand sizes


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
    restart_above: float = 10000.0  # mm^2: a pinch solve ending above this restarts open
    seed_steps: int = 6  # grid points per joint of the seed tables
    max_evals: int = 30  # per group solve
    max_time_ms: float = 20.0  # per frame, all groups together (a safety net)
    xtol: float = 0.05  # SLSQP stops when a step is below this in the scaled variables
    ftol_abs: float = 0.05  # mm^2: ... or the objective changes less than this
    ftol_rel: float = 1e-4  # ... or less than this fraction
    stop_decrease: float = 0.5  # mm^2: done when the Gauss-Newton model predicts less (0: off)
    skip_decrease: float = 1.0  # mm^2: keep the warm start when it predicts less than this
    # Per pinch finger: the robot's pinch place (mm) and where a person's pinch of that finger
    # usually meets (palm frame, hand sizes); a pinch moves both digits' targets to the place
    # (terms.anchor_pinches). None: the targets stay where the person's keypoints put them.
    pinch_anchors: dict[str, PinchAnchor] | None = None
    pinch_anchor_gain: float = 0.5  # robot mm per (scaled) mm a person moves a held pinch
    # The robot's own pinches (retarget/postures.py): a table file (a path, or a name in the
    # packaged presets folder) whose closed pinch a held pinch takes; None: the person's shape.
    pinch_postures: str | None = None
    # Human finger curl (MCP + PIP + DIP, degrees) from which a finger's targets blend toward
    # the robot's points at the person's joint angles, and from which they follow them wholly
    # (retarget.curl). None: the targets stay where the person's keypoints put them.
    curl_follow_deg: tuple[float, float] | None = None
    curl_abd_gain: float = 2.0  # robot abduction per unit of a person's finger splay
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
            data["pinch_thresholds"] = PinchThresholds(
                **{k: str(v) if k == "shape_model" else float(v) for k, v in th.items()}
            )
        if data.get("pinch_anchors") is not None:
            data["pinch_anchors"] = _anchors(data["pinch_anchors"], source)
        if data.get("curl_follow_deg") is not None:
            data["curl_follow_deg"] = tuple(data["curl_follow_deg"])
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
        if self.curl_follow_deg is not None:
            out["curl_follow_deg"] = list(self.curl_follow_deg)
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
        g = self.pinch_anchor_gain
        need(_finite(g) and 0 <= g <= 1, f"pinch_anchor_gain must be in [0, 1], got {g!r}")
        c = self.curl_follow_deg
        need(
            c is None or (len(c) == 2 and all(map(_finite, c)) and 0 <= c[0] < c[1] <= 360),
            f"curl_follow_deg must be null or [start, full] degrees, 0 <= start < full <= 360, "
            f"got {c!r}",
        )
        need(_finite(self.curl_abd_gain) and self.curl_abd_gain >= 0, "curl_abd_gain must be >= 0")
        need(self.size_frames >= 1, "size_frames must be >= 1")
        need(self.seed_every >= 0 and self.seed_steps >= 2, "need seed_every >= 0, seed_steps >= 2")
        bad = [c for c in self.seed_chains if c not in CHAINS]
        need(not bad, f"seed_chains {bad} not among {list(CHAINS)}")
        self.pinch_thresholds.validate(f"{source}: pinch_thresholds")
        if self.pinch_postures is not None:
            from dexhand.teleop.retarget.posture_table import load_table

            need(bool(self.pinch_anchors), "pinch_postures needs pinch_anchors (their places)")
            load_table(self.pinch_postures)  # a missing or bad file is named now, not mid-loop


def _anchors(raw: Any, source: str) -> dict[str, PinchAnchor]:
    """``pinch_anchors`` from YAML: finger -> {robot_mm: [x, y, z], human: [x, y, z]}."""
    from dexhand.teleop.pinch import PINCH_FINGERS

    out = {}
    if not isinstance(raw, dict):
        raise ValueError(f"{source}: pinch_anchors must map a finger to robot_mm and human")
    for finger, v in raw.items():
        ok = finger in PINCH_FINGERS and isinstance(v, dict) and set(v) == {"robot_mm", "human"}
        vecs = [tuple(float(x) for x in v[k]) for k in ("robot_mm", "human")] if ok else []
        if not ok or any(len(x) != 3 or not all(map(math.isfinite, x)) for x in vecs):
            raise ValueError(
                f"{source}: pinch_anchors.{finger} must be a pinch finger {PINCH_FINGERS} with "
                f"robot_mm: [x, y, z] and human: [x, y, z] (finite numbers), got {v!r}"
            )
        out[finger] = PinchAnchor(*vecs)  # type: ignore[arg-type]
    return out


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def load_retarget_config(path: str | Path | None = None) -> RetargetConfig:
    """The packaged default (``configs/retarget/default.yaml``) or the given YAML file."""
    return RetargetConfig.from_yaml(default_config_path() if path is None else path)
