"""Forward kinematics against an independent DH reference, hand-computed poses, the exported
models (pinocchio on the URDF, MuJoCo on the MJCF) and finite differences.

The reference FK below shares no code with ``robots/kinematics.py`` or ``model_export.py``: it
is the standard DH product written out, on the paper's tables and the palm layout typed in
from SPEC §1. The pinocchio and MuJoCo comparisons check the exported models (their bodies are
the FK's frames at q = 0, so they check the joint axes and the tree away from zero, and cannot
catch a misread table).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from dexhand.robots.model.export import build_mjcf, build_urdf
from dexhand.robots.model.hand_config import load_hand_config
from dexhand.robots.model.kinematics import ChainKinematics, HandKinematics

TIPS = ("index_tip", "middle_tip", "ring_tip", "thumb_tip")


# SPEC §1, typed in: (d mm, a mm, alpha deg, offset deg) per row; row 1 is fixed (q1 = 0).
FINGER_DH = [(17, 0, 90, 0), (0, 47, -90, 90), (0, 16, -90, 0), (0, 52.13, 0, 0), (0, 70, 0, 0)]
THUMB_DH = [
    (17, 24.34, 0, 90),
    (-36, 0, -90, -90),
    (46.12, 0, 90, 90),
    (0, 60.51, 0, 90),
    (0, 63.37, 0, 0),
]
# Palm layout (SPEC §1): DH base origin (mm) and its axes x0, y0, z0 in palm coordinates.
PALM = np.eye(3)
THUMB_AXES = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float).T  # x0=-z, y0=+y, z0=+x
LAYOUT = {
    "index": (FINGER_DH, (0, 45, 95), PALM),
    "middle": (FINGER_DH, (0, 0, 95), PALM),
    "ring": (FINGER_DH, (0, -45, 95), PALM),
    "thumb": (THUMB_DH, (25, 15, 30), THUMB_AXES),
}
CHAIN_ORDER = ("index", "middle", "ring", "thumb")  # servo-ID order


def _dh(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Rz(theta) Tz(d) Tx(a) Rx(alpha) as the textbook's closed-form matrix."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def reference_frames(chain: str, q: np.ndarray, literal: bool = False) -> list[np.ndarray]:
    """Palm <- frame after each of the 5 DH rows (metres) for q2..q5 = ``q`` (radians).

    The project's convention flips finger q2 (theta_2 = offset - q2), so that positive q2
    flexes toward the palm like q4 and q5; ``literal`` uses the table as printed.
    """
    table, origin, axes = LAYOUT[chain]
    joint = [0.0, *q]
    if chain != "thumb" and not literal:
        joint[1] = -joint[1]
    t = np.eye(4)
    t[:3, :3] = axes
    t[:3, 3] = np.asarray(origin, float) / 1000
    out = []
    for (d, a, alpha, offset), qi in zip(table, joint, strict=True):
        t = t @ _dh(np.radians(offset) + qi, d / 1000, a / 1000, np.radians(alpha))
        out.append(t)
    return out


def random_q(config, n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(config.lower, config.upper, size=(n, 16))


@pytest.fixture(scope="module", params=["convention", "literal"])
def config(request):
    return load_hand_config(convention=request.param)


@pytest.mark.parametrize("table", ["convention", "literal"])
def test_fk_matches_independent_dh_reference(table):
    """Every frame of every chain equals the DH product of SPEC §1 to 1e-9 (positions 1e-6 m).

    The packaged default must be the convention table; ``literal`` reproduces the printed one.
    """
    config = load_hand_config() if table == "convention" else load_hand_config(convention=table)
    assert [c.name for c in config.chains] == list(CHAIN_ORDER)
    kin = HandKinematics(config)
    qs = random_q(config, 40, seed=11)
    tips = kin.fingertips(qs)
    frames = kin.frames(qs)
    for n, q in enumerate(qs):
        for i, chain in enumerate(CHAIN_ORDER):
            ref = reference_frames(chain, q[4 * i : 4 * i + 4], literal=table == "literal")
            assert np.linalg.norm(tips[n, i] - ref[-1][:3, 3]) < 1e-6, (chain, q)
            # F0 is the frame after the fixed row 1, F_k the frame after row k + 1.
            np.testing.assert_allclose(frames[chain][n], np.stack(ref), atol=1e-9)


def test_hand_computed_index_poses(hand_config):
    """Index fingertip for poses worked out by hand from SPEC §1 (mm, palm frame).

    Beyond the q2 joint at (0, 45, 112) the straight finger is 47+16+52.13+70 = 185.13 mm
    long; positive q2 tilts it toward the palm normal +x (the convention; literally, -x). The
    abduction joint q3 sits at (0, 45, 159) and turns about -x (tip toward +y, the thumb); q4
    sits at (0, 45, 175) and turns about +y (toward +x), followed by 52.13 + 70 mm.
    """
    kin = HandKinematics(hand_config)
    s30, c30 = np.sin(np.radians(30)), np.cos(np.radians(30))
    s45, c45 = np.sin(np.radians(45)), np.cos(np.radians(45))
    s10, c10 = np.sin(np.radians(10)), np.cos(np.radians(10))
    cases = [
        ((0, 0, 0, 0), (0, 45, 297.13)),
        ((90, 0, 0, 0), (185.13, 45, 112)),
        ((30, 0, 0, 0), (185.13 * s30, 45, 112 + 185.13 * c30)),
        ((-10, 0, 0, 0), (-185.13 * s10, 45, 112 + 185.13 * c10)),
        ((0, 30, 0, 0), (0, 45 + 138.13 * s30, 159 + 138.13 * c30)),
        ((0, 0, 90, 0), (122.13, 45, 175)),
        ((0, 0, 45, 45), (52.13 * s45 + 70, 45, 175 + 52.13 * c45)),
    ]
    for q_deg, expected_mm in cases:
        q = np.zeros(16)
        q[:4] = np.radians(q_deg)
        tip = kin.fingertips(q)[0] * 1000
        np.testing.assert_allclose(tip, expected_mm, atol=1e-6, err_msg=f"index at {q_deg} deg")
        # The middle and ring fingers are the same chain 45 mm and 90 mm further along -y.
        for j in (1, 2):
            qj = np.zeros(16)
            qj[4 * j : 4 * j + 4] = np.radians(q_deg)
            shifted = np.asarray(expected_mm, float) - (0, 45 * j, 0)
            np.testing.assert_allclose(kin.fingertips(qj)[j] * 1000, shifted, atol=1e-6)


def test_hand_computed_thumb_poses(hand_config):
    """Thumb tip by hand (mm): at zero it points along +y, and q4 (thumb_mcp) bends it to +x.

    Base (25, 15, 30); row 1 moves 17 along +x and 24.34 along +y, row 2 moves -36 along +x,
    row 3 moves 46.12 along +y to the q4 joint, at (6, 85.46, 30) with its axis along -z,
    followed by 60.51 + 63.37 = 123.88 mm along +y at zero.
    """
    kin = HandKinematics(hand_config)
    s30, c30 = np.sin(np.radians(30)), np.cos(np.radians(30))
    cases = [
        ((0, 0, 0, 0), (6, 209.34, 30)),
        ((0, 0, 90, 0), (129.88, 85.46, 30)),
        ((0, 0, 30, 0), (6 + 123.88 * s30, 85.46 + 123.88 * c30, 30)),
    ]
    for q_deg, expected_mm in cases:
        q = np.zeros(16)
        q[12:] = np.radians(q_deg)
        tip = kin.fingertips(q)[3] * 1000
        np.testing.assert_allclose(tip, expected_mm, atol=1e-6, err_msg=f"thumb at {q_deg} deg")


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
