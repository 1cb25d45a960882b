"""Generated URDF/MJCF: names, limits, geometry, one source of the dynamics, the export command."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pinocchio as pin
import pytest
import yaml

from dexhand.lerobot_ext.cli import main
from dexhand.robots.model.export import build_mjcf, build_urdf
from dexhand.robots.model.hand_config import HandConfigError, default_config_path, parse_hand_config
from dexhand.robots.sim.scene import CAMERAS, add_cube, build_scene_spec
from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig


def test_urdf_names_and_limits_equal_config(hand_config, tmp_path):
    root = ET.fromstring(build_urdf(hand_config))
    links = {link.get("name") for link in root.iter("link")}
    assert {"palm", "thumb_tip", "index_tip", "middle_tip", "ring_tip"} <= links
    joints = {j.get("name"): j for j in root.iter("joint") if j.get("type") == "revolute"}
    assert list(joints) == hand_config.joint_names
    for name, lo, hi in zip(
        hand_config.joint_names, hand_config.lower, hand_config.upper, strict=True
    ):
        limit = joints[name].find("limit")
        assert float(limit.get("lower")) == pytest.approx(lo, abs=1e-11)
        assert float(limit.get("upper")) == pytest.approx(hi, abs=1e-11)
    path = tmp_path / "hand.urdf"
    path.write_text(build_urdf(hand_config))
    model = pin.buildModelFromUrdf(str(path))
    assert model.nq == 16
    np.testing.assert_allclose(model.lowerPositionLimit, _pin_order(model, hand_config.lower))
    np.testing.assert_allclose(model.upperPositionLimit, _pin_order(model, hand_config.upper))


def _pin_order(model, values):
    out = np.zeros(model.nq)
    names = list(model.names)
    from dexhand.robots.model.hand_config import load_hand_config

    for name, v in zip(load_hand_config().joint_names, values, strict=True):
        out[model.joints[names.index(name)].idx_q] = v
    return out


def test_mjcf_names_limits_and_actuators(hand_config):
    model = mujoco.MjModel.from_xml_string(build_mjcf(hand_config))
    assert model.njnt == 16 and model.nu == 16
    for name, lo, hi in zip(
        hand_config.joint_names, hand_config.lower, hand_config.upper, strict=True
    ):
        j = model.joint(name)
        np.testing.assert_allclose(j.range, [lo, hi], atol=1e-9)
        act = model.actuator(name)
        assert model.actuator_trnid[act.id, 0] == j.id
        np.testing.assert_allclose(act.ctrlrange, [lo, hi], atol=1e-9)
    for tip in ("palm", "thumb_tip", "index_tip", "middle_tip", "ring_tip"):
        assert model.body(tip) is not None and model.site(tip) is not None
    assert model.ngeom >= 1 + 4 * 5  # palm + one capsule per DH segment


# The hand config's servo dynamics, typed in (configs/hand/dexhand.yaml, SI units): the one
# source that the simulation and both exported models must carry.
KP = 10.0  # N m / rad
DAMPING = 0.35  # N m s / rad
ARMATURE = 0.002  # kg m^2
FORCE_LIMIT = 1.5  # N m
VELOCITY_LIMIT = 6.0  # rad / s (URDF only)
UPRIGHT_BOUND_DEG = 0.5
HELD_BOUND_DEG = 0.5


@pytest.mark.parametrize(
    "gravity",
    [(0, 0, -9.81), (9.81, 0, 0), (-9.81, 0, 0), (0, -9.81, 0)],
    ids=["upright", "palm-down", "palm-up", "sideways"],
)
def test_position_servos_hold_the_hand_under_gravity(hand_config, gravity):
    """A zero command holds every joint near zero for 1 s, whichever way gravity pulls.

    Upright (fingers along +z, the default -z gravity) the fingers balance and only the
    thumb's weight presses on its 0-degree limit: measured 0.023 deg; the bound 0.5 deg is 20x
    that, and it is half a step of the 1-degree resolution the teleop cares about. Turned over
    or on its side, the servos carry the weight: at rest each joint sits where the servo's
    torque kp * (0 - q) balances gravity's, q = tau_g / kp with kp = 10 (measured 0.215 deg at
    most, the MCP flexion; the bound 0.5 deg fails below kp = 4.3, e.g. the old kp = 3).
    """
    model = mujoco.MjModel.from_xml_string(build_mjcf(hand_config))
    model.opt.gravity[:] = gravity
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    tau_gravity = -data.qfrc_bias.copy()  # at rest, the bias force is gravity's alone
    for _ in range(500):  # 1 s at the 2 ms time step
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos))
    assert np.max(np.abs(data.qvel)) < 1e-3, "the hand is still moving after 1 s"
    q_deg = np.degrees(data.qpos)
    worst = hand_config.joint_names[int(np.argmax(np.abs(q_deg)))]
    bound = UPRIGHT_BOUND_DEG if gravity[2] else HELD_BOUND_DEG
    assert np.max(np.abs(q_deg)) < bound, f"{worst} sags {np.max(np.abs(q_deg)):.3f} deg"
    if not gravity[2]:
        np.testing.assert_allclose(q_deg, np.degrees(tau_gravity / KP), rtol=0.02, atol=0.01)
        assert np.max(np.abs(q_deg)) > 0.1  # gravity does load the joints in this pose


def _assert_servo_dynamics(model: mujoco.MjModel, what: str) -> None:
    """Every hinge and position servo of ``model`` carries the typed dynamics, exactly."""
    hinges = model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
    assert hinges.sum() == 16 and model.nu == 16, what
    dofs = model.jnt_dofadr[hinges]
    np.testing.assert_array_equal(model.dof_damping[dofs], DAMPING, err_msg=what)
    np.testing.assert_array_equal(model.dof_armature[dofs], ARMATURE, err_msg=what)
    assert np.all(model.actuator_gaintype == mujoco.mjtGain.mjGAIN_FIXED), what
    assert np.all(model.actuator_biastype == mujoco.mjtBias.mjBIAS_AFFINE), what
    np.testing.assert_array_equal(model.actuator_gainprm[:, 0], KP, err_msg=what)
    np.testing.assert_array_equal(model.actuator_biasprm[:, :3], [[0.0, -KP, 0.0]] * 16, what)
    assert np.all(model.actuator_forcelimited), what
    np.testing.assert_array_equal(
        model.actuator_forcerange, [[-FORCE_LIMIT, FORCE_LIMIT]] * 16, err_msg=what
    )


def test_sim_and_exports_carry_the_hand_config_dynamics(hand_config, tmp_path):
    """One source: the config's dynamics are what dexhand_sim, the env scene, the MJCF and the
    URDF use (the values typed above; the sim used to override the export's kp 3 / 0.05)."""
    d = hand_config.dynamics
    typed = (KP, DAMPING, ARMATURE, FORCE_LIMIT, VELOCITY_LIMIT)
    assert (d.kp, d.damping, d.armature, d.force_limit, d.velocity_limit) == typed
    robot = DexHandSim(DexHandSimConfig(calibration_dir=tmp_path))
    robot.connect()
    try:
        _assert_servo_dynamics(robot.sim.model, "dexhand_sim")
    finally:
        robot.disconnect()
    cube_scene = build_scene_spec(hand_config, customize=add_cube).compile()
    _assert_servo_dynamics(cube_scene, "hold_cube scene")
    _assert_servo_dynamics(mujoco.MjModel.from_xml_string(build_mjcf(hand_config)), "MJCF")
    limits = [j.find("limit") for j in ET.fromstring(build_urdf(hand_config)).iter("joint")]
    limits = [lim for lim in limits if lim is not None]
    assert len(limits) == 16
    assert {(float(lim.get("effort")), float(lim.get("velocity"))) for lim in limits} == {
        (FORCE_LIMIT, VELOCITY_LIMIT)
    }


def test_sim_hand_is_the_exported_hand(hand_config):
    """The sim scene adds only scene elements: its hand is the exported MJCF's, number for
    number (bodies, geoms, joints, servos), and its extra elements are lights, cameras, a sky."""
    exported = mujoco.MjModel.from_xml_string(build_mjcf(hand_config))
    sim = build_scene_spec(hand_config, gravity="palm_up").compile()
    for n in ("nbody", "njnt", "ngeom", "nsite", "nu", "nmat", "nmesh"):
        assert getattr(sim, n) == getattr(exported, n), n
    assert (exported.ncam, exported.nlight, exported.ntex) == (0, 0, 0)
    assert (sim.ncam, sim.nlight, sim.ntex) == (len(CAMERAS), 2, 1)
    assert [sim.camera(i).name for i in range(sim.ncam)] == list(CAMERAS)
    for field in (
        "body_parentid", "body_pos", "body_quat", "body_mass", "body_inertia", "body_ipos",
        "geom_type", "geom_size", "geom_pos", "geom_quat", "geom_friction", "geom_contype",
        "geom_conaffinity", "jnt_type", "jnt_axis", "jnt_range", "dof_damping", "dof_armature",
        "actuator_trnid", "actuator_gainprm", "actuator_biasprm", "actuator_forcerange",
        "actuator_ctrlrange", "site_pos",
    ):  # fmt: skip
        np.testing.assert_array_equal(getattr(sim, field), getattr(exported, field), field)
    np.testing.assert_array_equal(sim.opt.gravity, [-9.81, 0.0, 0.0])  # the scene's choice
    assert sim.opt.integrator == exported.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda d: d["dynamics"].update(kp=0), "dynamics.kp"),
        (lambda d: d["dynamics"].update(damping=-0.1), "dynamics.damping"),
        (lambda d: d["dynamics"].update(armature="0.002"), "dynamics.armature"),
        (lambda d: d["dynamics"].pop("force_limit"), "dynamics.force_limit"),
        (lambda d: d["dynamics"].update(velocity_limit=float("inf")), "dynamics.velocity_limit"),
        (lambda d: d["dynamics"].update(Kp=10), "dynamics.Kp"),
        (lambda d: d.pop("dynamics"), "dynamics"),
    ],
)
def test_bad_dynamics_field_is_named(edit, field):
    data = yaml.safe_load(default_config_path().read_text())
    edit(data)
    with pytest.raises(HandConfigError) as err:
        parse_hand_config(data, "bad.yaml")
    assert "bad.yaml" in str(err.value) and f"'{field}'" in str(err.value)


def test_export_command(tmp_path, capsys):
    assert main(["model", "export", "--format", "mjcf", "--out", str(tmp_path / "h.xml")]) == 0
    assert main(["model", "export", "--format", "urdf", "--out", str(tmp_path / "h.urdf")]) == 0
    mujoco.MjModel.from_xml_path(str(tmp_path / "h.xml"))
    pin.buildModelFromUrdf(str(tmp_path / "h.urdf"))
    assert "wrote MJCF" in capsys.readouterr().out
