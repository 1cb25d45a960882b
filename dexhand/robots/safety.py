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
   target last sent) or ``"present_position"`` (the joint as measured now). The step holds from
   *any* reference, inside or outside the joint limits.
4. **Limits.** A command never leaves the joint limits once its reference is inside them. From
   a reference outside them (a narrowed hand config, a pose beyond the limits at connect, a
   collision) the command moves toward the range by one step, and enters it as soon as one step
   reaches it: never a jump straight to the limit.

In one line: the command is the target clamped to ``[reference - step, reference + step]``
intersected with the limits, or, when that intersection is empty, the end of the step window
nearest the limits (:func:`step_window`). The bus robot quantises to servo ticks with
:func:`pick_tick`, which keeps rules 3 and 4 exact on the tick grid.

Each device documents its default reference: ``dexhand`` counts from the previous goal (no extra
bus read per command), ``dexhand_sim`` and the env from the present position.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from functools import lru_cache
from typing import Any

import numpy as np

TICK_TOLERANCE_DEG = 1e-9  # float noise of a tick converted to degrees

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


@lru_cache(maxsize=8)
def _action_keys(names: tuple[str, ...]) -> list[str]:
    return [f"{n}.pos" for n in names]


def action_targets(
    action: Mapping[str, Any], names: Sequence[str], previous: np.ndarray, who: str = ""
) -> np.ndarray:
    """Targets (degrees, ``names`` order) from ``{"<joint>.pos": value}`` (rules 1 and 2).

    Joints missing from ``action`` take their value from ``previous`` (the previous goals).
    """
    keys = _action_keys(tuple(names))
    if len(action) == len(keys):  # the usual command, every joint once: one array, checked
        try:
            target = np.array([action[k] for k in keys], dtype=float)
        except (KeyError, TypeError, ValueError):
            target = None  # the checks below name the problem
        if target is not None and target.shape == (len(keys),) and np.isfinite(target).all():
            return target
    prefix = f"{who}: " if who else ""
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

    ``[reference - max_step, reference + max_step]`` intersected with the joint limits; where
    the reference is more than one step outside the limits the intersection is empty and the
    window is the single point one step from the reference toward the limits (clamping to the
    limits instead would jump the whole distance in one command).
    """
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    if max_step is None:
        return lower.copy(), upper.copy()
    reference = np.asarray(reference, dtype=float)
    step_lo, step_hi = reference - max_step, reference + max_step
    # Each limit clamped into the step: the intersection where there is one, else both ends
    # at the step's end nearest the limits.
    lo = np.minimum(np.maximum(lower, step_lo), step_hi)
    hi = np.minimum(np.maximum(upper, step_lo), step_hi)
    return lo, hi


def safe_command(
    target: np.ndarray,
    reference: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    max_step: float | None,
) -> np.ndarray:
    """``target`` clamped to :func:`step_window` (rules 3 and 4)."""
    lo, hi = step_window(reference, lower, upper, max_step)
    return np.clip(np.asarray(target, dtype=float), lo, hi)


def pick_tick(
    goal: float,
    lo: float,
    hi: float,
    reference: float | None,
    to_deg: Callable[[int], float],
    nearest: Callable[[float], float],
    tick_range: tuple[int, int],
) -> int:
    """The servo tick for ``goal`` degrees inside one joint's window ``[lo, hi]`` (rules 3, 4).

    ``to_deg`` maps a tick to degrees, ``nearest(deg)`` gives the (fractional) tick of an angle,
    ``tick_range`` is the calibrated range. The nearest tick to ``goal`` inside the window wins;
    rounding never steps out of the window, so never out of the limits. A window narrower than
    a tick may hold none (entering the limits from outside, or the single point of a reference
    far outside them): then the tick just outside it on the ``reference``'s side, which is still
    within one step of the reference (a reference is itself a tick).
    """
    t_min, t_max = tick_range
    tol = TICK_TOLERANCE_DEG

    def clamp(t: float) -> int:
        return min(max(int(t), t_min), t_max)

    def inside(t: int) -> bool:
        return lo - tol <= to_deg(t) <= hi + tol

    first = clamp(round(nearest(goal)))
    if inside(first):  # the common case: one rounding, no search
        return first
    near = [t for t in (clamp(first - 1), clamp(first + 1)) if inside(t)]
    if near:
        return min(near, key=lambda t: (abs(to_deg(t) - goal), t))
    around = {clamp(math.floor(nearest(v)) + k) for v in (goal, lo, hi) for k in (0, 1)}
    side = goal if reference is None else reference
    return min(around, key=lambda t: (abs(to_deg(t) - side), t))
