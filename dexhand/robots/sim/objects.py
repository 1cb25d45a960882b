"""Scene objects of the object tasks: what is drawn per episode, and the episode's rules in time.

One module for the gym env (:mod:`dexhand.envs`) and the ``dexhand_sim`` robot, so
that both build the same scene, draw the same object for the same seed and run the same
episode schedule (the hand turns over, the object is let go) on the same physics.

* :func:`sample_object`: the object of one episode (shape, size, place) from a seed;
* :func:`add_object`: the scene's one free ``object`` body, a geom per shape, and the weld (to a
  mocap holder) that holds a ``pinch_object`` cube out to the hand until it is let go;
* :class:`ObjectScene`: puts a drawn object in a running simulation and applies the schedule.

The object body carries one geom per shape (compiled at the largest size); an episode enables
one of them and sets its size, the body's mass and inertia (from the object's density), so
re-randomising needs no recompilation and the renderers (built for one model) keep working.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np  # noqa: E402

from dexhand.robots.mujoco_headless import mujoco  # noqa: E402
from dexhand.tasks import FLIP_START, FLIP_STEPS  # noqa: E402

OBJECT = "object"  # body, free joint and weld name
SHAPES = ("cube", "sphere", "cylinder")  # order of the env state's shape one-hot
GRASP_DENSITY = 300.0  # kg/m^3, like the hold_cube cube
PINCH_DENSITY = 7800.0  # a steel cube (8-120 g): a gram-light one is flicked away by the squeeze
PALM_FACE_X = 0.012  # the palm box's face (12 mm half-thick), palm frame
PALM_HALF_Y = 0.058  # palm box half-width
PALM_Z = (0.0, 0.095)  # wrist edge, finger-root edge
FRICTION = (1.0, 0.01, 0.001)
COLORS = {
    "cube": (0.9, 0.5, 0.1, 1.0),
    "sphere": (0.2, 0.6, 0.9, 1.0),
    "cylinder": (0.3, 0.8, 0.3, 1.0),
}
# The episode schedule (control ticks from the episode start): the hand turns over from
# FLIP_START for FLIP_STEPS ticks (the task registry's, as hold_cube); a held object is let go
# at RELEASE, when the turn starts.
RELEASE = FLIP_START


@dataclass(frozen=True)
class SceneObject:
    """The object of one episode, in the palm frame (metres; quaternion wxyz)."""

    shape: str
    size: tuple[float, float, float]  # full extents along the body's own x, y, z
    pos: tuple[float, float, float]  # centre at the episode start
    quat: tuple[float, float, float, float]
    held: bool = False  # True: welded in place (held out to the hand) until RELEASE
    finger: str | None = None  # pinch_object: the finger its place calls for
    density: float = GRASP_DENSITY  # kg/m^3


def turn_gravity(fraction: float) -> np.ndarray:
    """Gravity in the palm frame when the hand's turn is ``fraction`` (0..1) done.

    Palm up -> fingers down -> palm down: the object slides toward the curled fingers, not out
    through the open wrist side of the hand.
    """
    theta = np.pi * float(np.clip(fraction, 0.0, 1.0))
    return 9.81 * np.array([-np.cos(theta), 0.0, np.sin(theta)])


def turn_fraction(step: int) -> float:
    """Fraction of the turn done after ``step`` control ticks of an episode."""
    return float(np.clip((step - FLIP_START) / FLIP_STEPS, 0.0, 1.0))


def _quat_about_x(angle: float) -> np.ndarray:
    return np.array([np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0])


def _quat_x_to(v: np.ndarray) -> np.ndarray:
    """The shortest rotation taking the x axis to the direction ``v``."""
    v = np.asarray(v, dtype=float) / np.linalg.norm(v)
    axis = np.cross([1.0, 0.0, 0.0], v)
    s, c = np.linalg.norm(axis), v[0]
    if s < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0]) if c > 0 else np.array([0.0, 0.0, 0.0, 1.0])
    half = np.arctan2(s, c) / 2
    return np.concatenate([[np.cos(half)], np.sin(half) * axis / s])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


# Ranges of the drawn objects (m). grasp_hold: a cube edge (turned up to 45 degrees about the
# palm normal), a sphere diameter, or a cylinder lying on the palm (diameter, length) whose axis
# points anywhere in the palm plane; the centre anywhere that keeps the footprint on the palm and
# clear of the open hand (the thumb's base stands out of the palm near the wrist) by
# PLACE_MARGIN. pinch_object: a 10-25 mm steel cube held out within PINCH_BOX of the place where
# the thumb meets the finger the place calls for (PINCH_PLACES: the middle's near its pinch
# task's pose; the index's and ring's where this hand's thumb meets them side-on, as their
# fingertip-to-fingertip poses drop a squeezed cube; the boxes are 10 mm or more apart, so the
# place names the finger), two faces across that pinch's line (PINCH_AXES), any roll.
GRASP_SIZE = (0.030, 0.060)
CYLINDER_LENGTH = (0.040, 0.060)
PLACE_MARGIN = 0.006
GRASP_BANDS = ((-0.058, -0.015), (-0.015, 0.015), (0.015, 0.058))  # ring side, middle, index side
PINCH_SIZE = (0.010, 0.025)
PINCH_PLACES = {
    "index": (0.088, 0.044, 0.124),
    "middle": (0.118, 0.066, 0.030),
    "ring": (0.086, 0.070, 0.140),
}
PINCH_BOX = 0.008
# Thumb-to-finger direction of the pinch at each place (the end caps' line of the expert's pinch
# of a 17 mm object there): the held cube turns two faces across it.
PINCH_AXES = {
    "index": (0.543, -0.828, 0.136),
    "middle": (0.502, -0.677, 0.538),
    "ring": (0.759, -0.511, 0.402),
}


def sample_object(kind: str, seed: int) -> SceneObject:
    """The object of an episode: ``kind`` "grasp" (grasp_hold) or "pinch" (pinch_object).

    Deterministic in ``seed`` (its own generator: the same seed draws the same object in the env
    and in ``dexhand_sim``). A grasp object is redrawn until it clears the open hand by
    PLACE_MARGIN (the thumb's fixed base stands out of the palm near the wrist)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x0B1EC7]))
    if kind == "grasp":
        # Shape, then size and lateral band (uniform), then turn and place until it fits;
        # a size and band with no room (a large object beside the thumb's base; a cube over
        # about 50 mm anywhere) are redrawn. So the places the thumb's base leaves free (near
        # the finger roots on its side) come up as often as the open side of the palm, and
        # sizes stay spread: no one cage covers most episodes.
        shape = SHAPES[int(rng.integers(len(SHAPES)))]
        for _ in range(100):
            d = float(rng.uniform(*GRASP_SIZE))
            length = float(rng.uniform(*CYLINDER_LENGTH))
            band = GRASP_BANDS[int(rng.integers(len(GRASP_BANDS)))]
            for _ in range(200):
                obj = _draw_grasp(rng, shape, d, length, band)
                if obj is not None and _clearance(obj, open_hand_points()) >= PLACE_MARGIN:
                    return obj
        raise RuntimeError("no grasp object placement clears the hand")  # pragma: no cover
    if kind == "pinch":
        finger = tuple(PINCH_PLACES)[int(rng.integers(len(PINCH_PLACES)))]
        pos = np.asarray(PINCH_PLACES[finger]) + rng.uniform(-PINCH_BOX, PINCH_BOX, 3)
        d = float(rng.uniform(*PINCH_SIZE))
        # Two faces across the thumb-to-finger line, any roll about it.
        axis = np.asarray(PINCH_AXES[finger])
        quat = _quat_mul(_quat_x_to(axis), _quat_about_x(rng.uniform(0.0, np.pi / 2)))
        place, q = tuple(float(v) for v in pos), tuple(float(v) for v in quat)
        return SceneObject("cube", (d, d, d), place, q, True, finger, PINCH_DENSITY)
    raise ValueError(f"object kind must be 'grasp' or 'pinch', got {kind!r}")


def _draw_grasp(
    rng: np.random.Generator, shape: str, d: float, length: float, band: tuple[float, float]
) -> SceneObject | None:
    """One draw of turn and place; None where it does not fit on the palm that way."""
    if shape == "cylinder":
        size = (d, d, length)
        # Lying down: the body's z (the axis) turned into the palm plane, then about x.
        lie = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])  # z -> -y
        quat = _quat_mul(_quat_about_x(rng.uniform(0.0, np.pi)), lie)
    elif shape == "cube":
        size = (d, d, d)
        quat = _quat_about_x(rng.uniform(-np.pi / 4, np.pi / 4))
    else:
        size = (d, d, d)
        quat = np.array([1.0, 0.0, 0.0, 0.0])
    half_y, half_z = _footprint(size, quat)
    y_max = PALM_HALF_Y - half_y - PLACE_MARGIN
    z_lo, z_hi = PALM_Z[0] + half_z + PLACE_MARGIN, PALM_Z[1] - half_z - PLACE_MARGIN
    y_lo, y_hi = max(-y_max, band[0]), min(y_max, band[1])
    if y_hi <= y_lo or z_hi <= z_lo:
        return None
    y = float(rng.uniform(y_lo, y_hi))
    z = float(rng.uniform(z_lo, z_hi))
    x = PALM_FACE_X + d / 2 + 0.0005  # resting on the palm (0.5 mm drop)
    return SceneObject(shape, size, (x, y, z), tuple(float(v) for v in quat))


def _footprint(size: tuple[float, float, float], quat: np.ndarray) -> tuple[float, float]:
    """Half extents (y, z) of the object's bounding box in the palm frame."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(quat, float))
    half = np.abs(rot.reshape(3, 3)) @ (np.asarray(size) / 2)
    return float(half[1]), float(half[2])


HOLDER = "object_holder"  # the mocap body the weld holds a held object to
MAX_HALF = max(GRASP_SIZE[1], CYLINDER_LENGTH[1], PINCH_SIZE[1]) / 2


def add_object(spec: mujoco.MjSpec) -> None:
    """The free ``object`` body (one geom per shape, sized per episode) and its holder weld."""
    body = spec.worldbody.add_body(name=OBJECT, pos=[PALM_FACE_X + 0.02, 0.0, 0.05])
    body.add_freejoint(name=OBJECT)
    types = {
        "cube": mujoco.mjtGeom.mjGEOM_BOX,
        "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
        "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    }
    for shape, gtype in types.items():
        body.add_geom(
            name=f"{OBJECT}_{shape}",
            type=gtype,
            # Compiled at the largest size: MuJoCo's compile-time bounding volumes then cover
            # every episode's size (grown past them, a geom sank up to 10 mm into the palm
            # before place() also ran mj_setConst; kept as the margin that does not rely on it).
            size=[MAX_HALF] * 3,
            density=GRASP_DENSITY,
            rgba=list(COLORS[shape]),
            contype=1,
            conaffinity=1,
            condim=4,
            friction=list(FRICTION),
        )
    body.add_site(name=OBJECT, size=[0.003] * 3)
    holder = spec.worldbody.add_body(name=HOLDER, mocap=True, pos=[PALM_FACE_X + 0.02, 0.0, 0.05])
    holder.add_site(name=HOLDER, size=[0.001] * 3, rgba=[0, 0, 0, 0])
    spec.add_equality(
        name=OBJECT,
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1=OBJECT,
        name2=HOLDER,
        active=False,
        data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0],
    )


def _mass_inertia(obj: SceneObject) -> tuple[float, np.ndarray]:
    """Mass (kg) and principal inertia (kg m^2) of the solid ``obj``, axes of the body."""
    shape, (a, b, c), density = obj.shape, obj.size, obj.density
    if shape == "cube":
        m = density * a * b * c
        return m, m / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    if shape == "sphere":
        r = a / 2
        m = density * 4 / 3 * np.pi * r**3
        return m, np.full(3, 0.4 * m * r * r)
    r, length = a / 2, c
    m = density * np.pi * r * r * length
    side = m * (3 * r * r + length * length) / 12
    return m, np.array([side, side, 0.5 * m * r * r])


class ObjectScene:
    """The object of a running simulation: placing a drawn object, the schedule, measurements."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, chains: list[str]):
        self.model, self.data = model, data
        self.body = model.body(OBJECT).id
        self.geoms = {s: model.geom(f"{OBJECT}_{s}").id for s in SHAPES}
        self.qadr = model.joint(OBJECT).qposadr[0]
        self.dadr = model.joint(OBJECT).dofadr[0]
        self.weld = model.equality(OBJECT).id
        self.mocap = model.body(HOLDER).mocapid[0]
        # Geom id -> chain name, for the hand's geoms (named "<chain>_...").
        self._chain_of = {}
        for g in range(model.ngeom):
            name = model.geom(g).name.split("_")[0]
            if name in chains:
                self._chain_of[g] = name
        self.current: SceneObject | None = None
        self.start = np.zeros(3)
        self._scratch = mujoco.MjData(model)

    def place(self, obj: SceneObject) -> None:
        """Put ``obj`` in the scene at rest (after the hand's reset; runs mj_forward)."""
        m, d = self.model, self.data
        half = np.asarray(obj.size) / 2
        for shape, g in self.geoms.items():
            on = shape == obj.shape
            if obj.shape == "cube":
                size = half
            elif obj.shape == "sphere":
                size = np.array([half[0], 0.0, 0.0])
            else:
                size = np.array([half[0], half[2], 0.0])
            if on:
                m.geom_size[g] = size
                m.geom_rbound[g] = float(np.linalg.norm(half)) if shape != "sphere" else half[0]
                m.geom_aabb[g] = [0.0, 0.0, 0.0, *half]
            m.geom_contype[g] = m.geom_conaffinity[g] = 1 if on else 0
            m.geom_rgba[g, 3] = 1.0 if on else 0.0
        mass, inertia = _mass_inertia(obj)
        m.body_mass[self.body] = mass
        m.body_inertia[self.body] = inertia
        m.body_ipos[self.body] = 0.0
        m.body_iquat[self.body] = [1.0, 0.0, 0.0, 0.0]
        # The constants derived from masses (subtree masses, inverse weights) at qpos0: without
        # this the object would move as if it had the compiled (largest) mass. It computes on
        # scratch data (it would put the hand back at qpos0).
        mujoco.mj_setConst(m, self._scratch)
        d.qpos[self.qadr : self.qadr + 3] = obj.pos
        d.qpos[self.qadr + 3 : self.qadr + 7] = obj.quat
        d.qvel[self.dadr : self.dadr + 6] = 0.0
        d.mocap_pos[self.mocap] = obj.pos
        d.mocap_quat[self.mocap] = obj.quat
        d.eq_active[self.weld] = obj.held
        self.current = obj
        mujoco.mj_forward(m, d)
        self.start = self.pose()[0]

    def apply_schedule(self, step: int) -> None:
        """Gravity of tick ``step`` of the episode, and the let-go of a held object."""
        self.model.opt.gravity[:] = turn_gravity(turn_fraction(step))
        if step >= RELEASE:
            self.data.eq_active[self.weld] = False

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.xpos[self.body].copy(), self.data.xquat[self.body].copy()

    def drift(self) -> float:
        """Distance (m) of the object's centre from where the episode put it."""
        return float(np.linalg.norm(self.pose()[0] - self.start))

    def touching(self) -> set[str]:
        """Names of the chains (fingers and thumb) in contact with the object."""
        d = self.data
        geom = self.geoms[self.current.shape] if self.current else -1
        out = set()
        for k in range(d.ncon):
            g1, g2 = d.contact[k].geom1, d.contact[k].geom2
            if geom in (g1, g2):
                chain = self._chain_of.get(g2 if g1 == geom else g1)
                if chain is not None:
                    out.add(chain)
        return out


# ------------------------------------------------------------------------------- geometry

LINK_RADIUS = 0.008  # the hand's capsules (dexhand.robots.model.export.ModelOptions)


def quat_matrix(quat: np.ndarray) -> np.ndarray:
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(quat, dtype=float))
    return rot.reshape(3, 3)


def signed_distance(shape: str, size: tuple[float, float, float], p: np.ndarray) -> np.ndarray:
    """Signed distance (m) from points ``p`` (..., 3) in the object's frame to its surface."""
    h = np.asarray(size, dtype=float) / 2
    if shape == "cube":
        q = np.abs(p) - h
        return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(-1), 0.0)
    if shape == "sphere":
        return np.linalg.norm(p, axis=-1) - h[0]
    d = np.stack([np.linalg.norm(p[..., :2], axis=-1) - h[0], np.abs(p[..., 2]) - h[2]], -1)
    return np.minimum(d.max(-1), 0.0) + np.linalg.norm(np.maximum(d, 0.0), axis=-1)


def object_distance(obj: SceneObject, points: np.ndarray) -> np.ndarray:
    """Signed distance from palm-frame ``points`` (..., 3) to ``obj`` at its start pose."""
    local = (np.asarray(points) - np.asarray(obj.pos)) @ quat_matrix(np.asarray(obj.quat))
    return signed_distance(obj.shape, obj.size, local)


def _clearance(obj: SceneObject, capsule_points: np.ndarray) -> float:
    return float(object_distance(obj, capsule_points).min() - LINK_RADIUS)


@lru_cache(maxsize=1)
def open_hand_points() -> np.ndarray:
    """Points along the open hand's capsule axes (the default hand), 2 mm apart."""
    from dexhand.robots.model.hand_config import load_hand_config
    from dexhand.robots.model.kinematics import ChainKinematics

    out = []
    for chain in load_hand_config().chains:
        nodes = [chain.base[:3, 3], *ChainKinematics(chain).frames(np.zeros(4))[:, :3, 3]]
        for a, b in zip(nodes[:-1], nodes[1:], strict=True):
            n = max(2, int(np.linalg.norm(b - a) / 0.002) + 1)
            out.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
    return np.concatenate(out)


def object_env_state(
    tips: np.ndarray, pose: tuple[np.ndarray, np.ndarray], turn: float, obj: SceneObject, task: str
) -> np.ndarray:
    """The 32-number ``environment_state`` of object task ``task`` (the env's layout:
    fingertips 12, a zero task one-hot 4, object position 3 and quaternion 4, turn 1, then the
    object's shape one-hot 3, its size 3 and the object task's one-hot 2)."""
    from dexhand.tasks import OBJECT_TASKS

    shape = np.eye(len(SHAPES))[SHAPES.index(obj.shape)]
    which = np.eye(len(OBJECT_TASKS))[OBJECT_TASKS.index(task)]
    parts = [np.ravel(tips), np.zeros(4), pose[0], pose[1], [turn], shape, obj.size, which]
    return np.concatenate(parts).astype(np.float32)
