"""The one safety contract of every path to the hand's actuators.

Used by the ``dexhand`` bus robot, the ``dexhand_sim`` twin and the ``dexhand`` gym env, so a
command recorded, replayed or evaluated on any of them is made safe by the same rules, in this
order:

1. **Keys.** Unknown keys and values that are not numbers are a ``ValueError``. A joint missing
   from the action keeps its previous goal.
2. **NaN/inf.** A non-finite value in any joint rejects the whole action: nothing is applied and
   :class:`NonFiniteActionError` (a ``ValueError``) names the joints. A partial action would mix
   fresh and stale joint targets into a pose nobody commanded, and a warning would hide the
   solver bug that produced it; the error stops the control loop (and the robot's
   ``disconnect`` then switches the torque off).
3. **Step.** Each target is kept within ``max_relative_target`` degrees (LeRobot's option name;
   None: no step limit) of a reference chosen by ``step_reference``: ``"previous_goal"`` (the
   target last sent) or ``"present_position"`` (the joint as measured now).
4. **Limits.** The joint limits are applied last, so the result is inside them even when the
   reference is not (for example after a collision).

Each device documents its default reference: ``dexhand`` counts from the previous goal (no extra
bus read per command), ``dexhand_sim`` and the env from the present position.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

STEP_REFERENCES = ("previous_goal", "present_position")


class NonFiniteActionError(ValueError):
    """An action with NaN or inf in some joint; ``joints`` names them. Nothing was applied."""

    def __init__(self, joints: Sequence[str]):
        self.joints = list(joints)
        super().__init__(
            f"non-finite joint command (NaN or inf) for {self.joints}; nothing was sent"
        )


def validate_options(max_relative_target: float | None, step_reference: str, who: str) -> None:
    """Raise a ``ValueError`` naming ``who``'s option when a safety option is invalid."""
    if max_relative_target is not None and not max_relative_target > 0:
        raise ValueError(
            f"{who}.max_relative_target must be > 0 or None, got {max_relative_target}"
        )
    if step_reference not in STEP_REFERENCES:
        raise ValueError(
            f"{who}.step_reference must be one of {STEP_REFERENCES}, got {step_reference!r}"
        )


def check_finite(values: Sequence[float] | np.ndarray, names: Sequence[str]) -> None:
    """Raise :class:`NonFiniteActionError` naming every joint whose value is NaN or infinite."""
    bad = [n for n, v in zip(names, values, strict=True) if not math.isfinite(float(v))]
    if bad:
        raise NonFiniteActionError(bad)


def action_targets(
    action: Mapping[str, Any], names: Sequence[str], previous: np.ndarray, who: str = ""
) -> np.ndarray:
    """Targets (degrees, ``names`` order) from ``{"<joint>.pos": value}`` (rules 1 and 2).

    Joints missing from ``action`` take their value from ``previous`` (the previous goals).
    """
    prefix = f"{who}: " if who else ""
    keys = [f"{n}.pos" for n in names]
    unknown = sorted(set(action) - set(keys))
    if unknown:
        raise ValueError(
            f"{prefix}unknown action keys {unknown}; expected '<joint>.pos' keys such as {keys[:2]}"
        )
    target = np.array(previous, dtype=float, copy=True)
    for i, key in enumerate(keys):
        if key in action:
            try:
                target[i] = float(action[key])
            except (TypeError, ValueError) as err:
                raise ValueError(
                    f"{prefix}action {key!r} is not a number: {action[key]!r}"
                ) from err
    check_finite(target, names)
    return target


def step_window(
    reference: np.ndarray, lower: np.ndarray, upper: np.ndarray, max_step: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """The allowed interval ``[lo, hi]`` per joint (rules 3 and 4; ``lo <= hi`` always).

    ``reference +- max_step`` taken into the joint limits: clamping a target to this interval
    is the same as clamping it to the step window and then to the limits.
    """
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    if max_step is None:
        return lower.copy(), upper.copy()
    reference = np.asarray(reference, dtype=float)
    lo = np.clip(reference - max_step, lower, upper)
    hi = np.clip(reference + max_step, lower, upper)
    return lo, hi


def safe_command(
    target: np.ndarray,
    reference: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    max_step: float | None,
) -> np.ndarray:
    """``target`` kept within ``max_step`` of ``reference``, then inside the joint limits."""
    lo, hi = step_window(reference, lower, upper, max_step)
    return np.clip(np.asarray(target, dtype=float), lo, hi)
