"""Forward kinematics and Jacobians vs pinocchio (URDF), MuJoCo (MJCF) and finite differences."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from dexhand.robots.hand_config import load_hand_config
from dexhand.robots.kinematics import ChainKinematics, HandKinematics
from dexhand.robots.model_export import build_mjcf, build_urdf

TIPS = ("index_tip", "middle_tip", "ring_tip", "thumb_tip")


def random_q(config, n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(config.lower, config.upper, size=(n, 16))


@pytest.fixture(scope="module", params=["convention", "literal"])
def config(request):
    return load_hand_config(convention=request.param)


def test_fk_matches_pinocchio_on_urdf(config, tmp_path):
    path = tmp_path / "hand.urdf"
    path.write_text(build_urdf(config))
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    kin = HandKinematics(config)
    qs = random_q(config, 50)
    ours = kin.fingertips(qs)
    for q, tips in zip(qs, ours, strict=True):
        qp = pin.neutral(model)
        for name, value in zip(config.joint_names, q, strict=True):
            qp[model.joints[model.getJointId(name)].idx_q] = value
        pin.framesForwardKinematics(model, data, qp)
        for i, tip in enumerate(TIPS):
            ref = data.oMf[model.getFrameId(tip)].translation
            # Chains are in servo-ID order: index, middle, ring, thumb.
            assert np.linalg.norm(ref - tips[i]) < 1e-6


def test_fk_matches_mujoco_on_mjcf(config):
    model = mujoco.MjModel.from_xml_string(build_mjcf(config))
    data = mujoco.MjData(model)
    kin = HandKinematics(config)
    qs = random_q(config, 50, seed=1)
    ours = kin.fingertips(qs)
    frames = kin.frames(qs)
    for n, q in enumerate(qs):
        for name, value in zip(config.joint_names, q, strict=True):
            data.qpos[model.joint(name).qposadr[0]] = value
        mujoco.mj_kinematics(model, data)
        for i, tip in enumerate(TIPS):
            assert np.linalg.norm(data.site(tip).xpos - ours[n, i]) < 1e-6
            assert np.linalg.norm(data.body(tip).xpos - ours[n, i]) < 1e-6
        # Intermediate frames too: the origin of F_k is the origin of body link_{k+1}.
        for chain in config.chains:
            for k in range(1, 4):
                body = data.body(f"{chain.name}_link{k + 1}").xpos
                assert np.linalg.norm(body - frames[chain.name][n, k, :3, 3]) < 1e-6


def test_jacobian_matches_finite_differences(hand_config):
    rng = np.random.default_rng(2)
    for chain in hand_config.chains:
        kin = ChainKinematics(chain)
        q = rng.uniform(chain.lower, chain.upper, size=(20, 4))
        for frame in (2, 3, 4):
            jac = kin.jacobian(q, frame=frame)
            eps = 1e-6
            for j in range(4):
                dq = np.zeros(4)
                dq[j] = eps
                plus = kin.frames(q + dq)[:, frame, :3, 3]
                minus = kin.frames(q - dq)[:, frame, :3, 3]
                np.testing.assert_allclose(jac[:, :, j], (plus - minus) / (2 * eps), atol=1e-8)


def test_tip_fast_equals_frames(hand_config):
    for chain in hand_config.chains:
        kin = ChainKinematics(chain)
        q = np.random.default_rng(3).uniform(chain.lower, chain.upper, size=(1000, 4))
        np.testing.assert_allclose(kin.tip_fast(q), kin.tip(q), atol=1e-12)


def test_sign_convention_flexion_toward_palm(hand_config):
    """Every flexion joint moves its fingertip toward +x (out of the palm face) from zero."""
    kin = HandKinematics(hand_config)
    zero = kin.fingertips(np.zeros(16))
    flexion = [n for n in hand_config.joint_names if n.endswith(("_mcp_flex", "_pip", "_dip"))]
    flexion += ["thumb_mcp", "thumb_ip"]
    for name in flexion:
        i = hand_config.joint_names.index(name)
        q = np.zeros(16)
        q[i] = np.radians(20)
        moved = kin.fingertips(q)[i // 4] - zero[i // 4]
        assert moved[0] > 0.005, f"{name} should flex toward the palm (+x), moved {moved}"
    literal = HandKinematics(load_hand_config(convention="literal"))
    q = np.zeros(16)
    q[0] = np.radians(20)
    assert (literal.fingertips(q) - literal.fingertips(np.zeros(16)))[0, 0] < 0


def test_zero_pose_matches_spec(hand_config):
    """SPEC §1: at zero the fingers are straight along +z: 95 mm base + 17+47+16+52.13+70 mm."""
    tips = HandKinematics(hand_config).fingertips(np.zeros(16))
    np.testing.assert_allclose(tips[:3, 2], 0.29713, atol=1e-9)
    np.testing.assert_allclose(tips[:3, 1], [0.045, 0.0, -0.045], atol=1e-9)
    np.testing.assert_allclose(tips[:3, 0], 0.0, atol=1e-9)


def test_thumb_can_reach_finger_tips(hand_config):
    """The palm layout lets the thumb tip meet the index, middle and ring tips."""
    kin = HandKinematics(hand_config)
    rng = np.random.default_rng(4)
    thumb = kin.chains[3]
    t = thumb.tip_fast(rng.uniform(thumb.lower, thumb.upper, size=(200_000, 4)))
    for i in range(3):
        c = kin.chains[i]
        f = c.tip_fast(rng.uniform(c.lower, c.upper, size=(200_000, 4)))
        # Nearest pair between the two clouds on a coarse grid: occupied cells in common.
        cells_t = {tuple(v) for v in np.floor(t / 0.01).astype(int)}
        cells_f = {tuple(v) for v in np.floor(f / 0.01).astype(int)}
        assert cells_t & cells_f, f"thumb cannot reach the {c.spec.name} fingertip"


def test_hand_fingertips_equal_each_chain(hand_config):
    """The stacked all-chain pass equals the per-chain FK, batched and for one configuration."""
    kin = HandKinematics(hand_config)
    rng = np.random.default_rng(7)
    q = rng.uniform(kin.lower, kin.upper, size=(5, 3, 16))
    for qq in (q, q[0, 0]):
        tips = kin.fingertips(qq)
        expected = np.stack([c.tip(p) for c, p in zip(kin.chains, kin.split(qq), strict=True)], -2)
        np.testing.assert_allclose(tips, expected, atol=1e-12)
    with pytest.raises(ValueError, match="16 joint values"):
        kin.fingertips(np.zeros(15))
