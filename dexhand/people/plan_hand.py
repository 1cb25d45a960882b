"""A plan's human hand: a pose per tick and what the retargeted robot made of it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexhand.people.synthetic_hand import HandAngles


@dataclass
class PlanHand:
    """The operator's hand for one plan: a pose per tick and the simulated robot's answer."""

    frames: list[HandAngles]
    robot_deg: np.ndarray  # (T, 16) the live retargeter's output, noise-free, no filter
    errors_mm: list[float]  # per keyframe: points_error at its judging tick
    score: float


def interpolate(poses: list[HandAngles], keys: list[int], n: int) -> list[HandAngles]:
    """One pose per tick: linear between the keyframes, the first before, the last after."""
    out = []
    for t in range(n):
        i = int(np.searchsorted(keys, t, side="right"))
        if i == 0:
            out.append(poses[0])
        elif i >= len(keys):
            out.append(poses[-1])
        else:
            s = (t - keys[i - 1]) / (keys[i] - keys[i - 1])
            out.append(poses[i - 1].lerp(poses[i], s))
    return out


def plan_keyframes(plan_deg: np.ndarray, every: int = 5, tol_deg: float = 0.05) -> list[int]:
    """Keyframe ticks of a plan: every ``every`` ticks up to its last change, and that tick."""
    moving = np.nonzero(np.abs(np.diff(plan_deg, axis=0)).max(axis=1) > tol_deg)[0]
    last = int(moving[-1]) + 1 if len(moving) else 0
    keys = list(range(0, last, every))
    return [*keys, last] if not keys or keys[-1] != last else keys
