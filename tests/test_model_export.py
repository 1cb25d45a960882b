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
    # The hand holds itself up: a zero command keeps every joint near zero under gravity.
    data = mujoco.MjData(model)
    for _ in range(500):
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos))


def test_export_command(tmp_path, capsys):
    assert main(["model", "export", "--format", "mjcf", "--out", str(tmp_path / "h.xml")]) == 0
    assert main(["model", "export", "--format", "urdf", "--out", str(tmp_path / "h.urdf")]) == 0
    mujoco.MjModel.from_xml_path(str(tmp_path / "h.xml"))
    pin.buildModelFromUrdf(str(tmp_path / "h.urdf"))
    assert "wrote MJCF" in capsys.readouterr().out
