"""URDF and MJCF of the hand, generated from the hand description.

Both files share one body tree per chain, mirroring :mod:`dexhand.robots.kinematics`:

* ``{chain}_base``: fixed to ``palm`` at the chain's DH base frame;
* ``{chain}_link{k}`` (k = 1..4): placed at ``F_{k-1} . Rz(offset_k)``, rotating about its own
  ``sign_k * z`` axis by the joint named in the config, so the joint angle is exactly q_k;
* ``{chain}_tip``: fixed at the end of the last DH row (the fingertip frame).

Geometry is simple on purpose: one capsule per DH segment (URDF: cylinder + sphere), a box palm.
The distal capsule stops one radius short of the tip, so two tips whose surfaces touch have
coincident tip points when they meet head on (what the pinch tasks measure).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import numpy as np
from scipy.spatial.transform import Rotation

from dexhand.robots.hand_config import ChainSpec, HandConfig
from dexhand.robots.kinematics import dh_constant, rot_z


@dataclass(frozen=True)
class ModelOptions:
    """Physical parameters of the generated models (SI units)."""

    link_radius: float = 0.008
    palm_half_size: tuple[float, float, float] = (0.012, 0.058, 0.0475)  # x, y, z
    density: float = 1000.0
    joint_damping: float = 0.05
    joint_armature: float = 0.002
    actuator_kp: float = 3.0  # N m / rad
    actuator_force: float = 1.5  # N m, roughly an STS3215's stall torque
    effort: float = 1.5
    velocity: float = 6.0  # rad/s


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


def chain_bodies(chain: ChainSpec) -> list[BodySpec]:
    """The body tree of one chain, in parent-before-child order."""
    rows = chain.dh
    consts = [dh_constant(r) for r in rows]
    bodies = [
        BodySpec(
            name=f"{chain.name}_base",
            parent="palm",
            pose=chain.base,
            segment=(rot_z(rows[0].offset) @ consts[0])[:3, 3],
        )
    ]
    parent_pose = rot_z(rows[0].offset) @ consts[0]
    for k in range(1, 5):
        bodies.append(
            BodySpec(
                name=f"{chain.name}_link{k}",
                parent=bodies[-1].name,
                pose=parent_pose @ rot_z(rows[k].offset),
                joint=chain.joint_names[k - 1],
                axis_sign=float(chain.signs[k - 1]),
                lower=float(chain.lower[k - 1]),
                upper=float(chain.upper[k - 1]),
                segment=consts[k][:3, 3],
                is_distal=k == 4,
            )
        )
        parent_pose = consts[k]
    bodies.append(BodySpec(name=f"{chain.name}_tip", parent=bodies[-1].name, pose=consts[4]))
    return bodies


def _fmt(values: np.ndarray | list[float]) -> str:
    return " ".join(f"{float(v):.12g}" for v in values)


def _quat_wxyz(rot: np.ndarray) -> np.ndarray:
    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    return np.array([w, x, y, z])


def _segment_fromto(body: BodySpec, radius: float) -> np.ndarray | None:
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


def build_mjcf(config: HandConfig, options: ModelOptions | None = None) -> str:
    """MJCF of the hand: bodies, capsule geoms, limited hinge joints and position actuators.

    Collision filtering: every hand geom collides with scene objects (conaffinity 1); among
    hand geoms only fingertip segments collide with each other (bit 2), so a pinch makes
    contact while curled links never lock against each other.
    """
    o = options or ModelOptions()
    px, py, pz = o.palm_half_size
    lines = [
        f'<mujoco model="{config.name}">',
        '  <compiler angle="radian" autolimits="true"/>',
        '  <option timestep="0.002" integrator="implicitfast"/>',
        "  <default>",
        f'    <joint type="hinge" damping="{o.joint_damping}" armature="{o.joint_armature}"/>',
        f'    <geom density="{o.density}" contype="1" conaffinity="0" friction="1 0.01 0.001"'
        ' rgba="0.85 0.85 0.88 1"/>',
        f'    <position kp="{o.actuator_kp}" forcerange="{-o.actuator_force} {o.actuator_force}"/>',
        '    <site size="0.003" rgba="1 0.2 0.2 1"/>',
        "  </default>",
        "  <worldbody>",
        '    <body name="palm">',
        f'      <geom name="palm" type="box" pos="0 0 {pz}" size="{px} {py} {pz}"'
        ' rgba="0.3 0.3 0.35 1"/>',
        '      <site name="palm" pos="0 0 0"/>',
    ]
    closing: list[str] = []
    actuators: list[str] = []
    for chain in config.chains:
        depth = 3
        for body in chain_bodies(chain):
            pad = "  " * depth
            pos, quat = body.pose[:3, 3], _quat_wxyz(body.pose[:3, :3])
            lines.append(f'{pad}<body name="{body.name}" pos="{_fmt(pos)}" quat="{_fmt(quat)}">')
            inner = pad + "  "
            if body.joint:
                lines.append(
                    f'{inner}<joint name="{body.joint}" axis="0 0 {body.axis_sign:g}"'
                    f' range="{body.lower:.12g} {body.upper:.12g}"/>'
                )
                actuators.append(
                    f'    <position name="{body.joint}" joint="{body.joint}"'
                    f' ctrlrange="{body.lower:.12g} {body.upper:.12g}"/>'
                )
            end = _segment_fromto(body, o.link_radius)
            if end is not None:
                tip_bits = ' contype="3" conaffinity="2"' if body.is_distal else ""
                lines.append(
                    f'{inner}<geom name="{body.name}" type="capsule" size="{o.link_radius}"'
                    f' fromto="0 0 0 {_fmt(end)}"{tip_bits}/>'
                )
            if body.name.endswith("_tip"):
                lines.append(f'{inner}<site name="{body.name}" pos="0 0 0"/>')
            depth += 1
        closing = ["  " * d + "</body>" for d in range(depth - 1, 2, -1)]
        lines.extend(closing)
    lines += ["    </body>", "  </worldbody>", "  <actuator>", *actuators, "  </actuator>"]
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------- URDF


def _origin(pose: np.ndarray) -> str:
    with warnings.catch_warnings():  # gimbal lock is harmless: the rotation is still exact
        warnings.simplefilter("ignore", UserWarning)
        rpy = Rotation.from_matrix(pose[:3, :3]).as_euler("xyz")  # URDF: fixed-axis r, p, y
    return f'<origin xyz="{_fmt(pose[:3, 3])}" rpy="{_fmt(rpy)}"/>'


def _urdf_link(name: str, end: np.ndarray | None, o: ModelOptions) -> list[str]:
    lines = [f"  <link name={quoteattr(name)}>"]
    if end is not None:
        length = float(np.linalg.norm(end))
        mid = end / 2.0
        # A cylinder along the segment: its z axis rotated onto the segment direction.
        rot, _ = Rotation.align_vectors([end / length], [[0.0, 0.0, 1.0]])
        pose = np.eye(4)
        pose[:3, :3] = rot.as_matrix()
        pose[:3, 3] = mid
        mass = o.density * np.pi * o.link_radius**2 * length
        inertia = mass * (3 * o.link_radius**2 + length**2) / 12.0
        axial = mass * o.link_radius**2 / 2.0
        shape = f'<cylinder radius="{o.link_radius}" length="{length:.9g}"/>'
        lines += [
            f'    <inertial>{_origin(pose)}<mass value="{mass:.6g}"/>'
            f'<inertia ixx="{inertia:.6g}" iyy="{inertia:.6g}" izz="{axial:.6g}"'
            ' ixy="0" ixz="0" iyz="0"/></inertial>',
            f"    <visual>{_origin(pose)}<geometry>{shape}</geometry></visual>",
            f"    <collision>{_origin(pose)}<geometry>{shape}</geometry></collision>",
        ]
    lines.append("  </link>")
    return lines


def build_urdf(config: HandConfig, options: ModelOptions | None = None) -> str:
    """URDF of the hand: the same tree as the MJCF, limits in radians."""
    o = options or ModelOptions()
    px, py, pz = o.palm_half_size
    box = f'<box size="{2 * px} {2 * py} {2 * pz}"/>'
    palm_origin = f'<origin xyz="0 0 {pz}" rpy="0 0 0"/>'
    lines = [
        '<?xml version="1.0"?>',
        f'<robot name="{config.name}">',
        '  <link name="palm">',
        f'    <inertial>{palm_origin}<mass value="0.3"/>'
        '<inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>',
        f"    <visual>{palm_origin}<geometry>{box}</geometry></visual>",
        f"    <collision>{palm_origin}<geometry>{box}</geometry></collision>",
        "  </link>",
    ]
    for chain in config.chains:
        for body in chain_bodies(chain):
            lines += _urdf_link(body.name, _segment_fromto(body, o.link_radius), o)
            if body.joint:
                lines += [
                    f'  <joint name="{body.joint}" type="revolute">',
                    f'    <parent link="{body.parent}"/><child link="{body.name}"/>',
                    f"    {_origin(body.pose)}",
                    f'    <axis xyz="0 0 {body.axis_sign:g}"/>',
                    f'    <limit lower="{body.lower:.12g}" upper="{body.upper:.12g}"'
                    f' effort="{o.effort}" velocity="{o.velocity}"/>',
                    "  </joint>",
                ]
            else:
                lines += [
                    f'  <joint name="{body.name}_fixed" type="fixed">',
                    f'    <parent link="{body.parent}"/><child link="{body.name}"/>',
                    f"    {_origin(body.pose)}",
                    "  </joint>",
                ]
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
