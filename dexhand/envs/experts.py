"""Scripted experts of the task suite: the target pose of each task and a ramp to it.

A pinch target is solved by inverse kinematics (the fingertip brought to the thumb tip); the
``hold_cube`` target is a caging grasp found by a grid search in the cube scene. The experts
demonstrate that every task is solvable and drive lerobot's own rollout loop in the tests.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.optimize import minimize

from dexhand.robots.model.hand_config import HandConfig, load_hand_config
from dexhand.robots.model.kinematics import HandKinematics
from dexhand.tasks import EPISODE_STEPS, PINCH_TASKS, THUMB, get_task


@lru_cache(maxsize=16)
def _pinch_pose_cached(source: str, convention: str, finger: str) -> tuple[float, ...]:
    hand = load_hand_config(source, convention)
    return tuple(_solve_pinch(hand, finger))


def _solve_pinch(hand: HandConfig, finger: str, gap_m: float = 0.002) -> np.ndarray:
    """Joint angles (degrees) that bring ``finger``'s tip to within ``gap_m`` of the thumb's.

    Among the touching poses, the one closest to the open hand (weighted, abduction counted
    four times) is chosen: SLSQP from seeded random starts, the gap as an inequality constraint.
    """
    kin = HandKinematics(hand)
    names = [c.name for c in hand.chains]
    fi, ti = names.index(finger), names.index(THUMB)
    f, t = kin.chains[fi], kin.chains[ti]
    lo = np.concatenate([f.lower, t.lower])
    hi = np.concatenate([f.upper, t.upper])
    weight = np.array([1.0, 4.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])

    def gap(x: np.ndarray) -> tuple[float, np.ndarray]:
        ff, tf = f.frames(x[:4]), t.frames(x[4:])
        d = ff[4, :3, 3] - tf[4, :3, 3]
        grad = np.concatenate(
            [2 * d @ f.jacobian_from_frames(ff), -2 * d @ t.jacobian_from_frames(tf)]
        )
        return float(d @ d), grad

    tol = gap_m**2
    constraint = {"type": "ineq", "fun": lambda x: tol - gap(x)[0], "jac": lambda x: -gap(x)[1]}
    rng = np.random.default_rng(0)
    best = None
    for _ in range(12):
        res = minimize(
            lambda x: (float(weight @ (x * x)), 2 * weight * x),
            rng.uniform(lo, hi),
            jac=True,
            bounds=list(zip(lo, hi, strict=True)),
            constraints=[constraint],
            method="SLSQP",
        )
        if gap(res.x)[0] <= tol * 1.05 and (best is None or res.fun < best.fun):
            best = res
    if best is None:
        raise RuntimeError(f"no pose brings the {finger} tip to the thumb tip (check the palm)")
    q = np.zeros(len(hand.joint_names))
    q[4 * fi : 4 * fi + 4] = best.x[:4]
    q[4 * ti : 4 * ti + 4] = best.x[4:]
    return np.degrees(q)


def pinch_pose(hand: HandConfig, finger: str) -> np.ndarray:
    """The scripted pinch target (all joint angles, degrees), other fingers open."""
    fingers = tuple(PINCH_TASKS.values())
    if finger not in fingers:
        raise ValueError(f"finger must be one of {fingers}, got {finger!r}")
    return np.array(_pinch_pose_cached(hand.source, hand.convention, finger))


def thumb_gaps(q_deg: np.ndarray, hand: HandConfig | None = None) -> dict[str, float]:
    """Kinematic thumb-tip-to-fingertip distances (m) of a pose (degrees), per pinch finger.

    The commanded-pose counterpart of the env's pinch test (``PINCH_THRESHOLD_M``): useful to
    check that a teleoperated or retargeted pose would count, without running the physics.
    """
    hand = hand or load_hand_config()
    n = len(hand.joint_names)
    q = np.radians(np.asarray(q_deg, dtype=float))
    if q.shape != (n,):
        raise ValueError(f"expected {n} joint angles, got shape {q.shape}")
    gaps = HandKinematics(hand).thumb_gaps(q)
    return {f: float(gaps[f]) for f in PINCH_TASKS.values()}


# Caging grasp over the cube (degrees per chain: mcp_flex, mcp_abd, pip, dip; thumb: cmc_abd,
# cmc_rot, mcp, ip). Chosen by a grid search in this scene over finger (mcp 40-80, pip 60-90,
# dip 30-90) and three thumb poses: this one kept the cube within 11 mm of its start through
# the turn (the thumb barely matters: the three fingers and the palm form the cage).
GRASP_FINGER = (60.0, 0.0, 90.0, 60.0)
GRASP_THUMB = (60.0, 20.0, 40.0, 30.0)


def grasp_pose(hand: HandConfig) -> np.ndarray:
    """The scripted hold_cube target (all joint angles, degrees)."""
    q = np.concatenate([GRASP_FINGER if c.type == "finger" else GRASP_THUMB for c in hand.chains])
    return np.clip(q, np.degrees(hand.lower), np.degrees(hand.upper))


def task_goal(task: str, hand: HandConfig | None = None) -> np.ndarray:
    """The scripted target pose of a task (joint angles, degrees, servo-ID order)."""
    spec = get_task(task)
    if spec.scene in ("grasp", "pinch"):
        raise ValueError(f"{task!r} has no fixed target: it depends on the episode's object")
    hand = hand or load_hand_config()
    if spec.finger is not None:
        return pinch_pose(hand, spec.finger)
    return grasp_pose(hand)


def expert_trajectory(
    task: str,
    n_steps: int = EPISODE_STEPS,
    start_deg: np.ndarray | None = None,
    ramp_steps: int = 20,
    hand: HandConfig | None = None,
) -> np.ndarray:
    """Joint targets (n_steps, n_joints), degrees: a smooth ramp from ``start_deg`` (default:
    the open hand) to the task's goal over ``ramp_steps`` steps, then the goal held."""
    if n_steps < 1 or ramp_steps < 1:
        raise ValueError(f"n_steps and ramp_steps must be >= 1, got {n_steps}, {ramp_steps}")
    goal = task_goal(task, hand)
    n = len(goal)
    start = np.zeros(n) if start_deg is None else np.asarray(start_deg, dtype=float)
    if start.shape != (n,):
        raise ValueError(f"start_deg must have {n} joint angles, got shape {start.shape}")
    s = np.clip(np.arange(1, n_steps + 1) / ramp_steps, 0.0, 1.0)
    s = 0.5 - 0.5 * np.cos(np.pi * s)  # smooth start and stop
    return (1 - s)[:, None] * start + s[:, None] * goal
