"""Scripted experts of the object tasks: they read the object from the observation and plan.

Reason for the length (about 400 lines): both experts share the rehearsal in a private scene.

* ``grasp_hold``: each finger's pose is picked from a joint grid by the geometry of the object
  as observed (shape, size, pose: signed distances from the finger's capsules): the finger that
  can reach the object presses on its upper side by a few millimetres, fingers that cannot stay
  open, and fingers whose distal links would hit each other are dropped. Several weightings of
  that choice give a few candidate grasps; the expert rehearses each in its own copy of the
  scene (the same physics, from the observed start) and performs the first that keeps the object
  within half the success drift through the turn. The approach is a pre-shape with the
  knuckles raised, then the close, so the fingers come down on the object instead of sweeping it.
* ``pinch_object``: the thumb's and the called finger's end caps are put on the two faces of the
  cube across the place's pinch line, squeezing it by 1-3 mm each, near the middle of the faces,
  their pads turned toward it (SLSQP from the pinch task's pose of the finger whose place is
  nearest, and from poses around it); each pinch is rehearsed, also from slightly perturbed
  starts, and the first that keeps the cube between the two (and no other finger) is used.

Which finger, how far to curl and where to press all follow from the object: a fixed pose
does not do (see :mod:`dexhand.envs.baselines`).
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterator
from functools import lru_cache
from typing import Any

import numpy as np
from scipy.optimize import minimize

from dexhand.envs.experts import pinch_pose
from dexhand.envs.hand_env import decode_object
from dexhand.robots.model.hand_config import HandConfig, load_hand_config
from dexhand.robots.model.kinematics import ChainKinematics
from dexhand.robots.safety import safe_command
from dexhand.robots.sim.objects import (
    FLIP_START,
    FLIP_STEPS,
    LINK_RADIUS,
    PINCH_AXES,
    PINCH_PLACES,
    ObjectScene,
    SceneObject,
    add_object,
    object_distance,
    quat_matrix,
    signed_distance,
)
from dexhand.robots.sim.scene import build_scene_spec
from dexhand.robots.sim.sim_robot import HandSim
from dexhand.tasks import HOLD_STEPS, get_task

PRE_STEPS = 15  # ramp from the start to the pre-shape ...
CLOSE_STEPS = 15  # ... then to the grasp: closed by tick 30, before the turn (45)
PINCH_RAMP_STEPS = 25
PINCH_PRESSES = (0.002, 0.001, 0.003)  # squeeze per side (m), tried in turn
PINCH_STARTS = 12
PINCH_VARIANTS = 2  # extra rehearsals of a pinch from perturbed starts ...
VARIANT_POS_M = 0.0003  # ... the cube moved up to this, the joints up to 0.2 degrees
PINCH_ON_FACE = 0.5  # a cap presses within this fraction of the half-width of its face's centre
STEP_LIMIT_DEG = 20.0  # the env's default safety step (rehearsals use the same)
# Finger joint grid (degrees: mcp_flex, mcp_abd, pip, dip), kept 10 degrees off the flexion
# limits: a joint pressed against its limit stops short of the planned contact.
FINGER_GRID = (
    np.arange(-10, 96, 5),
    np.arange(-30, 31, 10),
    np.arange(-10, 91, 10),
    np.arange(-10, 91, 10),
)
# The candidate weightings: (press depth m, least upward normal of the contact, weight of the
# contact's lateral offset from the object's centre vs. of the abduction).
GRASP_CANDIDATES = (
    (0.005, 0.8, 1.0),
    (0.003, 0.8, 1.0),
    (0.005, 0.4, 0.0),
    (0.007, 0.5, 0.5),
    (0.003, 0.3, 0.0),
)
PRE_RAISE_DEG = 25.0  # knuckle raise of the pre-shape
FINGER_GAP_M = 2 * LINK_RADIUS + 0.003  # distal links of two pressing fingers stay this apart


def _smooth(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * s)


# --------------------------------------------------------------------------------- grasp_hold


def _capsule_points(frames: np.ndarray, base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points along a chain's capsule axes (base, F0..F4; the distal one stops a radius short)
    for a batch of frames (N, 5, 4, 4): (N, M, 3) and each point's segment index (M,)."""
    nodes = [
        np.broadcast_to(base, frames[:, 0, :3, 3].shape),
        *(frames[:, k, :3, 3] for k in range(5)),
    ]
    d = nodes[5] - nodes[4]
    length = np.linalg.norm(d, axis=-1, keepdims=True)
    nodes[5] = nodes[4] + d * np.maximum(length - LINK_RADIUS, 1e-4) / length
    pts, seg = [], []
    for k, n in enumerate((1, 3, 2, 4, 5)):
        for t in np.linspace(0.0, 1.0, n + 1)[1:] if k else np.linspace(0.0, 1.0, n + 1):
            pts.append(nodes[k] * (1 - t) + nodes[k + 1] * t)
            seg.append(k)
    return np.stack(pts, 1), np.array(seg)


@lru_cache(maxsize=8)
def _finger_grid(
    source: str, convention: str, chain: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    spec = load_hand_config(source, convention).chains[chain]
    q = np.radians(np.array(list(itertools.product(*FINGER_GRID)), dtype=float))
    pts, seg = _capsule_points(ChainKinematics(spec).frames(q), spec.base[:3, 3])
    return q, pts, seg


def _finger_options(
    hand: HandConfig, chain: int, obj: SceneObject, press: float, nx_min: float, lateral: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The grid poses of one finger that press ``obj`` from above by about ``press``, best
    first: (joint angles rad, the points of the middle and distal links)."""
    q, pts, seg = _finger_grid(hand.source, hand.convention, chain)
    s = object_distance(obj, pts) - LINK_RADIUS
    s[:, seg == 0] = np.inf  # the fixed base segment
    k = s.argmin(1)
    depth = -s[np.arange(len(s)), k]
    idx = np.nonzero(np.abs(depth - press) <= 0.002)[0]
    if not len(idx):
        return []
    contact = pts[idx, k[idx]]
    rot = quat_matrix(np.asarray(obj.quat))
    local = (contact - np.asarray(obj.pos)) @ rot
    eps = 1e-4
    grad = (
        np.stack(
            [
                (
                    signed_distance(obj.shape, obj.size, local + eps * e)
                    - signed_distance(obj.shape, obj.size, local - eps * e)
                )
                for e in np.eye(3)
            ],
            -1,
        )
        @ rot.T
    )
    normal = grad / (np.linalg.norm(grad, axis=-1, keepdims=True) + 1e-12)
    keep = normal[:, 0] >= nx_min  # pressing down onto the palm, not pushing the object along it
    idx, contact = idx[keep], contact[keep]
    pos = np.asarray(obj.pos)
    cost = (
        np.abs(contact[:, 2] - pos[2])
        + lateral * np.abs(contact[:, 1] - pos[1])
        + (1 - lateral) * 0.02 * np.abs(q[idx, 1])
        + 3.0 * np.abs(depth[idx] - press)
        + 0.002 * np.abs(q[idx]).sum(1)
    )
    order = idx[np.argsort(cost)][:200]
    return [(q[i], pts[i][seg >= 2]) for i in order]


def grasp_candidates(hand: HandConfig, obj: SceneObject) -> list[tuple[np.ndarray, np.ndarray]]:
    """Candidate grasps of ``obj``: (pre-shape, grasp), joint angles in degrees."""
    out = []
    for press, nx_min, lateral in GRASP_CANDIDATES:
        goal = np.zeros(len(hand.joint_names))
        chosen: list[np.ndarray] = []
        for ci, chain in enumerate(hand.chains):
            if chain.type == "thumb":
                continue  # the thumb stays open: its base is by the wrist, away from the cage
            for q, links in _finger_options(hand, ci, obj, press, nx_min, lateral):
                if all(
                    np.linalg.norm(links[:, None] - c[None], axis=-1).min() >= FINGER_GAP_M
                    for c in chosen
                ):
                    chosen.append(links)
                    goal[4 * ci : 4 * ci + 4] = np.degrees(q)
                    break
        pre = goal.copy()
        for ci, chain in enumerate(hand.chains):
            if chain.type != "thumb" and np.any(goal[4 * ci : 4 * ci + 4]):
                pre[4 * ci] -= PRE_RAISE_DEG
        out.append((pre, goal))
    return out


def grasp_trajectory(
    start: np.ndarray, pre: np.ndarray, goal: np.ndarray, n_steps: int
) -> np.ndarray:
    """(n_steps, n_joints) degrees: start -> pre-shape -> grasp, then held."""
    t = np.arange(1, n_steps + 1)
    a = _smooth(t / PRE_STEPS)[:, None]
    b = _smooth((t - PRE_STEPS) / CLOSE_STEPS)[:, None]
    first = (1 - a) * start + a * pre
    return np.where(t[:, None] <= PRE_STEPS, first, (1 - b) * pre + b * goal)


class Rehearsal:
    """A private copy of the object scene in which the expert tries a plan before acting."""

    def __init__(self, hand: HandConfig):
        self.hand = hand
        self.sim = HandSim(hand, control_hz=30.0, spec=build_scene_spec(hand, customize=add_object))
        self.scene = ObjectScene(self.sim.model, self.sim.data, [c.name for c in hand.chains])
        self.lower, self.upper = np.degrees(hand.lower), np.degrees(hand.upper)

    def drift(
        self,
        start_deg: np.ndarray,
        obj: SceneObject,
        plan: np.ndarray,
        pinch: set[str] | None = None,
    ) -> float:
        """Largest drift (m) of the object from the end of the turn for HOLD_STEPS ticks;
        infinite if ``pinch`` is given and the chains touching the object differ from it."""
        self.sim.reset(np.radians(start_deg))
        self.scene.place(obj)
        end = FLIP_START + FLIP_STEPS
        worst = 0.0
        for step in range(1, end + HOLD_STEPS + 1):
            action = plan[min(step - 1, len(plan) - 1)]
            sent = safe_command(
                action, np.degrees(self.sim.q), self.lower, self.upper, STEP_LIMIT_DEG
            )
            self.sim.set_target(np.radians(sent))
            self.scene.apply_schedule(step)
            self.sim.tick()
            if step >= end:
                worst = max(worst, self.scene.drift())
                if pinch is not None and self.scene.touching() != pinch:
                    return np.inf
        return worst


# ------------------------------------------------------------------------------- pinch_object


def _end_cap(kin: ChainKinematics, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre of a chain's distal end cap and the distal link's direction."""
    f = kin.frames(q)
    a, b = f[3, :3, 3], f[4, :3, 3]
    u = (b - a) / np.linalg.norm(b - a)
    return b - LINK_RADIUS * u, u


def nearest_pinch_finger(pos: np.ndarray) -> str:
    """The finger whose pinch place (scene's PINCH_PLACES) is nearest to ``pos``."""
    return min(PINCH_PLACES, key=lambda f: float(np.linalg.norm(np.asarray(PINCH_PLACES[f]) - pos)))


def pinch_object_poses(
    hand: HandConfig,
    obj: SceneObject,
    finger: str | None = None,
    starts: int = PINCH_STARTS,
    near_deg: np.ndarray | None = None,
) -> Iterator[np.ndarray]:
    """Joint angles (degrees) that pinch the cube ``obj`` between the thumb and ``finger``
    (default: the finger its place calls for), other fingers open: one per start that
    converges. Start k: squeeze PINCH_PRESSES[k % n], kept near the pinch task's pose (k = 0;
    or near ``near_deg``, a pose of the hand's 16 joints, e.g. where a teleoperated pinch
    lands) or near a random pose around it, so that the solutions differ."""
    finger = finger or nearest_pinch_finger(np.asarray(obj.pos))
    names = [c.name for c in hand.chains]
    fi, ti = names.index(finger), names.index("thumb")
    kf, kt = ChainKinematics(hand.chains[fi]), ChainKinematics(hand.chains[ti])
    start = np.radians(pinch_pose(hand, finger) if near_deg is None else near_deg)
    q0 = np.concatenate([start[4 * fi : 4 * fi + 4], start[4 * ti : 4 * ti + 4]])
    margin = np.radians(3.0)
    lo = np.concatenate([hand.lower[4 * fi : 4 * fi + 4], hand.lower[4 * ti : 4 * ti + 4]]) + margin
    hi = np.concatenate([hand.upper[4 * fi : 4 * fi + 4], hand.upper[4 * ti : 4 * ti + 4]]) - margin
    centre = np.asarray(obj.pos)
    rest = q0.copy()  # the pose the solution is kept near (varied per start)
    # The pinch line: the cube's face normal nearest the place's thumb-to-finger direction.
    axes = quat_matrix(np.asarray(obj.quat)).T
    nominal = np.asarray(PINCH_AXES[finger])
    best = int(np.argmax(np.abs(axes @ nominal)))
    line = axes[best] * np.sign(axes[best] @ nominal)
    reach = 0.0

    def caps(x: np.ndarray):
        return (*_end_cap(kf, x[:4]), *_end_cap(kt, x[4:]))

    def cost(x: np.ndarray) -> float:
        cf, uf, ct, ut = caps(x)
        # Pads facing each other across the cube, near the pinch task's pose.
        return (
            0.05 * float(np.sum((x - rest) ** 2))
            + (1 + uf @ ut)
            + 0.5 * (2 + uf @ line - ut @ line)
        )

    def meet(x: np.ndarray) -> np.ndarray:
        """The caps on the two faces across the line, pressed in by the squeeze (0: met)."""
        cf, _, ct, _ = caps(x)
        return np.array([(cf - centre) @ line - reach, (centre - ct) @ line - reach]) * 100

    lateral = PINCH_ON_FACE * obj.size[0] / 2

    def on_faces(x: np.ndarray) -> np.ndarray:
        """>= 0 where both caps press within ``lateral`` of their face's centre."""
        cf, _, ct, _ = caps(x)
        off = [v - (v @ line) * line for v in (cf - centre, ct - centre)]
        return (lateral**2 - np.array([o @ o for o in off])) * 1e4

    rng = np.random.default_rng(0)
    bounds = list(zip(lo, hi, strict=True))
    constraints = [{"type": "eq", "fun": meet}, {"type": "ineq", "fun": on_faces}]
    for k in range(starts):
        rest = q0 if k == 0 else np.clip(q0 + rng.uniform(-0.4, 0.4, 8), lo, hi)
        press = PINCH_PRESSES[k % len(PINCH_PRESSES)]
        reach = obj.size[0] / 2 + LINK_RADIUS - press  # centre to cap centre
        x0 = rest
        res = minimize(
            cost,
            np.clip(x0, lo, hi),
            bounds=bounds,
            method="SLSQP",
            constraints=constraints,
            options={"maxiter": 300},
        )
        if np.abs(meet(res.x)).max() < 0.05 and on_faces(res.x).min() > -1e-3:  # 0.5 mm
            q = np.zeros(len(hand.joint_names))
            q[4 * fi : 4 * fi + 4], q[4 * ti : 4 * ti + 4] = res.x[:4], res.x[4:]
            yield np.degrees(q)


def pinch_trajectory(start: np.ndarray, goal: np.ndarray, n_steps: int) -> np.ndarray:
    s = _smooth(np.arange(1, n_steps + 1) / PINCH_RAMP_STEPS)[:, None]
    return (1 - s) * start + s * goal


# ------------------------------------------------------------------------------------ expert


class ObjectExpert:
    """The demonstrator of an object task: ``expert(obs) -> action`` (degrees, float32).

    It plans once, from the first observation of an episode (``agent_pos`` and the object in
    ``environment_state``); call ``reset()`` at each episode start.
    """

    def __init__(self, task: str, hand: HandConfig | None = None, drift_goal: float | None = None):
        spec = get_task(task)
        if spec.scene not in ("grasp", "pinch"):
            raise ValueError(f"task {task!r} is not an object task")
        self.task, self.kind = task, spec.scene
        self.hand = hand or load_hand_config()
        self.drift_goal = 0.5 * spec.success_m if drift_goal is None else drift_goal
        self._rehearsal: Rehearsal | None = None
        self.reset()

    def reset(self) -> None:
        self._plan: np.ndarray | None = None
        self._step = 0

    def plan(self, start_deg: np.ndarray, obj: SceneObject, n_steps: int = 150) -> np.ndarray:
        """The joint targets (n_steps, n_joints), degrees, for an episode with ``obj``."""
        if self._rehearsal is None:
            self._rehearsal = Rehearsal(self.hand)
        if self.kind == "pinch":
            finger = nearest_pinch_finger(np.asarray(obj.pos))
            plans = (
                pinch_trajectory(start_deg, g, n_steps)
                for g in pinch_object_poses(self.hand, obj, finger)
            )
            pinch = {finger, "thumb"}
        else:
            plans = (
                grasp_trajectory(start_deg, p, g, n_steps)
                for p, g in grasp_candidates(self.hand, obj)
            )
            pinch = None
        # A pinch is rehearsed also from slightly different starts (the observation is rounded
        # to float32, and a squeezed cube's fate is sensitive to it): the worst case counts.
        rng = np.random.default_rng(0)
        variants = [(start_deg, obj)]
        for _ in range(PINCH_VARIANTS if pinch else 0):
            jitter = np.asarray(obj.pos) + rng.uniform(-1.0, 1.0, 3) * VARIANT_POS_M
            moved = dataclasses.replace(obj, pos=tuple(float(v) for v in jitter))
            variants.append((start_deg + rng.uniform(-1.0, 1.0, start_deg.shape) * 0.2, moved))
        best, best_drift = None, np.inf
        for plan in plans:
            drift = 0.0
            for start, seen in variants:
                drift = max(drift, self._rehearsal.drift(start, seen, plan, pinch))
                if drift > self.drift_goal:
                    break
            if best is None or drift < best_drift:
                best, best_drift = plan, drift
            if drift <= self.drift_goal:
                break
        if best is None:  # no pose reaches the cube: stay open (the episode fails)
            best = np.repeat(start_deg[None], n_steps, axis=0)
        return best

    def prepare(self, obs: dict[str, Any]) -> None:
        """Plan for the episode whose first observation is ``obs``, without taking a step."""
        if self._plan is None:
            start = np.asarray(obs["agent_pos"], dtype=float)
            self._plan = self.plan(start, decode_object(obs["environment_state"]))

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        self.prepare(obs)
        action = self._plan[min(self._step, len(self._plan) - 1)]
        self._step += 1
        return action.astype(np.float32)
