"""The pinch postures' table file (retarget/postures.py): where it is, and reading it checked."""

from __future__ import annotations

import json
import math
from functools import lru_cache
from importlib import resources
from pathlib import Path

from dexhand.robots.model.kinematics import LeanChain

DEFAULT_TABLE = "pinch_postures.json"
SIGNED = ("index", "middle", "ring", "thumb")  # the digits of a hand's signature
SIGNATURE_TOL_MM = 0.5


def table_path(name: str) -> Path:
    """A table file: a path, or a name in the packaged retarget presets folder."""
    path = Path(name)
    if path.is_absolute() or path.exists():
        return path
    return Path(str(resources.files("dexhand.configs") / "retarget" / name))


def hand_signature(chains: dict[str, LeanChain]) -> list[float]:
    """The hand a table is for: each digit's fingertip (mm) at two joint configurations."""
    out = []
    for digit in SIGNED:
        for q in ([0.0] * 4, [0.3] * 4):
            out += [round(v, 1) for v in chains[digit].fk(q)[0][4]]
    return out


@lru_cache(maxsize=4)
def load_table(name: str) -> tuple[float, int, dict[str, list], tuple[float, ...]]:
    """(step mm, half, finger -> poses_deg[i][j][k] of 8 angles, the hand's signature); a
    bad file is a ``ValueError`` naming it and what is wrong."""
    path = table_path(name)
    try:
        data = json.loads(path.read_text())
        step, half = float(data["step_mm"]), int(data["half"])
        fingers = {f: v["poses_deg"] for f, v in data["fingers"].items()}
        signature = tuple(float(v) for v in data["hand_tips_mm"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"pinch postures {path}: unreadable ({err})") from err
    n = 2 * half + 1
    for f, poses in fingers.items():
        flat = _flat(poses, [n, n, n, 8])
        if f not in ("index", "middle", "ring") or flat is None:
            raise ValueError(
                f"pinch postures {path}: {f!r} must be a pinch finger with a {n}x{n}x{n} grid "
                "of 8 angles (finger, then thumb)"
            )
        if not all(isinstance(a, int | float) and math.isfinite(a) for a in flat):
            raise ValueError(f"pinch postures {path}: {f}'s angles must be finite numbers")
    if not step > 0:
        raise ValueError(f"pinch postures {path}: step_mm must be > 0, got {step}")
    return step, half, fingers, signature


def table_fits(name: str, chains: dict[str, LeanChain]) -> bool:
    """Whether the table was made for the hand of ``chains`` (its joint angles mean the same
    pinch only on that hand: a design candidate of the optimiser retargets without it)."""
    want, got = load_table(name)[3], hand_signature(chains)
    return len(want) == len(got) and all(
        abs(a - b) <= SIGNATURE_TOL_MM for a, b in zip(want, got, strict=True)
    )


def _flat(nested, shape: list[int]) -> list | None:
    """The leaves of a nested list of ``shape``, or None when it has another shape."""
    if not shape:
        return [nested]
    if not isinstance(nested, list) or len(nested) != shape[0]:
        return None
    out: list = []
    for item in nested:
        leaves = _flat(item, shape[1:])
        if leaves is None:
            return None
        out += leaves
    return out
