"""Generated URDF/MJCF: names, limits, geometry and the export command."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from dexhand.lerobot_ext.cli import main
from dexhand.robots.model_export import build_mjcf, build_urdf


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
    from dexhand.robots.hand_config import load_hand_config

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


KP = 3.0  # N m / rad: the README's position-servo gain
UPRIGHT_BOUND_DEG = 0.5
HELD_BOUND_DEG = 1.5


@pytest.mark.parametrize(
    "gravity",
    [(0, 0, -9.81), (9.81, 0, 0), (-9.81, 0, 0), (0, -9.81, 0)],
    ids=["upright", "palm-down", "palm-up", "sideways"],
)
def test_position_servos_hold_the_hand_under_gravity(hand_config, gravity):
    """A zero command holds every joint near zero for 1 s, whichever way gravity pulls.

    Upright (fingers along +z, the default -z gravity) the fingers balance and only the
    thumb's weight presses on its 0-degree limit: measured 0.025 deg; the bound 0.5 deg is 20x
    that, and it is half a step of the 1-degree resolution the teleop cares about. Turned over
    or on its side, the servos carry the weight: at rest each joint sits where the servo's
    torque kp * (0 - q) balances gravity's, q = tau_g / kp (measured 0.72 deg at most, the
    MCP flexion; the bound 1.5 deg fails when the gain drops to MuJoCo's default kp = 1).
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


def test_export_command(tmp_path, capsys):
    assert main(["model", "export", "--format", "mjcf", "--out", str(tmp_path / "h.xml")]) == 0
    assert main(["model", "export", "--format", "urdf", "--out", str(tmp_path / "h.urdf")]) == 0
    mujoco.MjModel.from_xml_path(str(tmp_path / "h.xml"))
    pin.buildModelFromUrdf(str(tmp_path / "h.urdf"))
    assert "wrote MJCF" in capsys.readouterr().out
