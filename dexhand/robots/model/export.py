"""The hand as a MuJoCo ``MjSpec`` (saved as MJCF) and as a URDF, built from the hand description.

One body tree per chain, whose frames are the frames of :mod:`dexhand.robots.model.kinematics` at
q = 0, so the models hold no kinematics of their own:

* ``{chain}_base``: the chain's DH base frame, fixed to ``palm``;
* ``{chain}_link{k}`` (k = 1..4): frame ``F_{k-1}``, turning by the joint named in the config
  about its own ``sign_k * z`` axis (the axis of joint k), so the joint angle is exactly q_k;
* ``{chain}_tip``: frame ``F4``, the fingertip (a site in the MJCF).

Each body's pose in its parent is the transform between the two frames; its capsule runs from
its origin to its child's. Geometry is simple on purpose: one capsule per DH segment (URDF:
cylinder), a box palm. The distal capsule stops one radius short of the tip, so two tips whose
surfaces touch have coincident tip points when they meet head on (what the pinch tasks measure).

The dynamics (servo gain, damping, armature, force and velocity limits) are the hand config's
``dynamics`` section; :class:`ModelOptions` holds only geometry and the physics step. The
simulation (:mod:`dexhand.robots.sim.scene`) compiles this same spec with a scene around it.
"""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from dexhand.robots.model.hand_config import ChainSpec, HandConfig  # noqa: E402
from dexhand.robots.model.kinematics import ChainKinematics  # noqa: E402
from dexhand.robots.mujoco_headless import mujoco  # noqa: E402


@dataclass(frozen=True)
class ModelOptions:
    """Geometry and physics step of the generated models (SI units); dynamics: the hand config."""

    link_radius: float = 0.008
    palm_half_size: tuple[float, float, float] = (0.012, 0.058, 0.0475)  # x, y, z
    density: float = 1000.0
    friction: tuple[float, float, float] = (1.0, 0.01, 0.001)
    timestep: float = 0.002  # s, the largest physics step (the sim divides its tick by it)


@dataclass(frozen=True)
class BodySpec:
    """One body of a chain: its pose in the parent body, its joint (if any) and its segment."""

    name: str
    parent: str
    pose: np.ndarray  # (4, 4) parent <- body
    joint: str | None = None
    axis_sign: float = 1.0
    lower: float = 0.0
    upper: float = 0.0
    segment: np.ndarray | None = None  # end point of the capsule from the body origin
    is_distal: bool = False


def _relative(parent: np.ndarray, child: np.ndarray) -> np.ndarray:
    """``parent^-1 . child`` for rigid transforms."""
    out = np.eye(4)
    rot_t = parent[:3, :3].T
    out[:3, :3] = rot_t @ child[:3, :3]
    out[:3, 3] = rot_t @ (child[:3, 3] - parent[:3, 3])
    return out


def chain_bodies(chain: ChainSpec) -> list[BodySpec]:
    """The body tree of one chain, in parent-before-child order (frames: the module docstring)."""
    frames = ChainKinematics(chain).frames(np.zeros(4))  # F0..F4 in palm coordinates
    world = [chain.base, *frames]  # base, link1..link4 (F0..F3), tip (F4)
    names = [f"{chain.name}_base", *(f"{chain.name}_link{k}" for k in range(1, 5))]
    names.append(f"{chain.name}_tip")
    poses = [chain.base] + [_relative(world[i - 1], world[i]) for i in range(1, 6)]
    bodies = []
    for i, (name, pose) in enumerate(zip(names, poses, strict=True)):
        k = i - 1  # joint index of link k + 1
        bodies.append(
            BodySpec(
                name=name,
                parent="palm" if i == 0 else names[i - 1],
                pose=pose,
                joint=chain.joint_names[k] if 0 <= k < 4 else None,
                axis_sign=float(chain.signs[k]) if 0 <= k < 4 else 1.0,
                lower=float(chain.lower[k]) if 0 <= k < 4 else 0.0,
                upper=float(chain.upper[k]) if 0 <= k < 4 else 0.0,
                segment=poses[i + 1][:3, 3] if i < 5 else None,
                is_distal=i == 4,
            )
        )
    return bodies


def _quat_wxyz(rot: np.ndarray) -> np.ndarray:
    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    return np.array([w, x, y, z])


def _segment_end(body: BodySpec, radius: float) -> np.ndarray | None:
    if body.segment is None:
        return None
    end = np.asarray(body.segment, float)
    length = float(np.linalg.norm(end))
    if length < 1e-9:
        return None
    if body.is_distal:
        end = end * max(length - radius, 1e-4) / length
    return end


# --------------------------------------------------------------------------------------- MJCF


def build_hand_spec(config: HandConfig, options: ModelOptions | None = None) -> mujoco.MjSpec:
    """The hand as an editable spec: bodies, capsules, limited hinges and position servos.

    Collision filtering: every hand geom collides with scene objects (conaffinity 1); among
    hand geoms only fingertip segments collide with each other (bit 2), so a pinch makes
    contact while curled links never lock against each other.
    """
    o = options or ModelOptions()
    dyn = config.dynamics
    spec = mujoco.MjSpec()
    spec.modelname = config.name
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    spec.compiler.savecompiled = False  # to_xml: the spec as written, every number exact
    spec.option.timestep = o.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    main = spec.default
    main.joint.type = mujoco.mjtJoint.mjJNT_HINGE
    main.joint.damping = [dyn.damping, 0.0, 0.0]  # MuJoCo's damping polynomial: linear only
    main.joint.armature = dyn.armature
    main.geom.density = o.density
    main.geom.contype, main.geom.conaffinity = 1, 0
    main.geom.friction = list(o.friction)
    main.geom.rgba = [0.85, 0.85, 0.88, 1.0]
    main.actuator.set_to_position(kp=dyn.kp)  # force = kp (ctrl - q), no velocity term
    main.actuator.forcerange = [-dyn.force_limit, dyn.force_limit]
    main.site.size = [0.003, 0.005, 0.005]
    main.site.rgba = [1.0, 0.2, 0.2, 1.0]

    px, py, pz = o.palm_half_size
    palm = spec.worldbody.add_body(name="palm")
    palm.add_geom(
        name="palm",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[0.0, 0.0, pz],
        size=[px, py, pz],
        rgba=[0.3, 0.3, 0.35, 1.0],
    )
    palm.add_site(name="palm")
    for chain in config.chains:
        parent = palm
        for body in chain_bodies(chain):
            child = parent.add_body(
                name=body.name, pos=body.pose[:3, 3], quat=_quat_wxyz(body.pose[:3, :3])
            )
            if body.joint:
                child.add_joint(
                    name=body.joint, axis=[0.0, 0.0, body.axis_sign], range=[body.lower, body.upper]
                )
                spec.add_actuator(
                    name=body.joint,
                    target=body.joint,
                    trntype=mujoco.mjtTrn.mjTRN_JOINT,
                    ctrlrange=[body.lower, body.upper],
                )
            end = _segment_end(body, o.link_radius)
            if end is not None:
                geom = child.add_geom(
                    name=body.name,
                    type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                    size=[o.link_radius, 0.0, 0.0],
                    fromto=[0.0, 0.0, 0.0, *end],
                )
                if body.is_distal:
                    geom.contype, geom.conaffinity = 3, 2
            if body.name.endswith("_tip"):
                child.add_site(name=body.name)
            parent = child
    return spec


def build_mjcf(config: HandConfig, options: ModelOptions | None = None) -> str:
    """MJCF of :func:`build_hand_spec` (MuJoCo's own writer; numbers saved exactly)."""
    return build_hand_spec(config, options).to_xml()


# --------------------------------------------------------------------------------------- URDF


def _num(values: np.ndarray | list[float] | float) -> str:
    """Shortest exact decimal of each value (``repr``), space separated."""
    return " ".join(repr(float(v)) for v in np.atleast_1d(values))


def _origin(parent: ET.Element, pose: np.ndarray) -> None:
    with warnings.catch_warnings():  # gimbal lock is harmless: the rotation is still exact
        warnings.simplefilter("ignore", UserWarning)
        rpy = Rotation.from_matrix(pose[:3, :3]).as_euler("xyz")  # URDF: fixed-axis r, p, y
    ET.SubElement(parent, "origin", xyz=_num(pose[:3, 3]), rpy=_num(rpy))


def _shape(link: ET.Element, pose: np.ndarray, tag: str, **attrs: str) -> None:
    """``<visual>`` and ``<collision>`` of one shape at ``pose``."""
    for kind in ("visual", "collision"):
        node = ET.SubElement(link, kind)
        _origin(node, pose)
        ET.SubElement(ET.SubElement(node, "geometry"), tag, **attrs)


def _inertial(link: ET.Element, pose: np.ndarray, mass: float, diag: tuple[float, ...]) -> None:
    node = ET.SubElement(link, "inertial")
    _origin(node, pose)
    ET.SubElement(node, "mass", value=_num(mass))
    ixx, iyy, izz = (_num(v) for v in diag)
    ET.SubElement(node, "inertia", ixx=ixx, iyy=iyy, izz=izz, ixy="0", ixz="0", iyz="0")


def _urdf_link(robot: ET.Element, name: str, end: np.ndarray | None, o: ModelOptions) -> None:
    link = ET.SubElement(robot, "link", name=name)
    if end is None:
        return
    length = float(np.linalg.norm(end))
    # A cylinder along the segment: its z axis rotated onto the segment direction.
    rot, _ = Rotation.align_vectors([end / length], [[0.0, 0.0, 1.0]])
    pose = np.eye(4)
    pose[:3, :3] = rot.as_matrix()
    pose[:3, 3] = end / 2.0
    mass = o.density * np.pi * o.link_radius**2 * length
    inertia = mass * (3 * o.link_radius**2 + length**2) / 12.0
    axial = mass * o.link_radius**2 / 2.0
    _inertial(link, pose, mass, (inertia, inertia, axial))
    _shape(link, pose, "cylinder", radius=_num(o.link_radius), length=_num(length))


def build_urdf(config: HandConfig, options: ModelOptions | None = None) -> str:
    """URDF of the hand: the same tree as the MJCF, limits in radians."""
    o = options or ModelOptions()
    dyn = config.dynamics
    px, py, pz = o.palm_half_size
    robot = ET.Element("robot", name=config.name)
    palm = ET.SubElement(robot, "link", name="palm")
    palm_pose = np.eye(4)
    palm_pose[2, 3] = pz
    _inertial(palm, palm_pose, 0.3, (1e-3, 1e-3, 1e-3))
    _shape(palm, palm_pose, "box", size=_num([2 * px, 2 * py, 2 * pz]))
    for chain in config.chains:
        for body in chain_bodies(chain):
            _urdf_link(robot, body.name, _segment_end(body, o.link_radius), o)
            name, kind = (body.joint, "revolute") if body.joint else (f"{body.name}_fixed", "fixed")
            joint = ET.SubElement(robot, "joint", name=name, type=kind)
            ET.SubElement(joint, "parent", link=body.parent)
            ET.SubElement(joint, "child", link=body.name)
            _origin(joint, body.pose)
            if body.joint:
                ET.SubElement(joint, "axis", xyz=_num([0.0, 0.0, body.axis_sign]))
                ET.SubElement(
                    joint,
                    "limit",
                    lower=_num(body.lower),
                    upper=_num(body.upper),
                    effort=_num(dyn.force_limit),
                    velocity=_num(dyn.velocity_limit),
                )
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
