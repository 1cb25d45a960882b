"""The retargeter (paper eq. (1)): kinematics, gradient, limits, invariance, pinches, CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from dexhand.robots.model.kinematics import ChainKinematics, LeanChain
from dexhand.tasks import PINCH_THRESHOLD_M
from dexhand.teleop.palm_frame import to_palm
from dexhand.teleop.pinch import PinchThresholds, pinch_activations
from dexhand.teleop.retarget.config import RetargetConfig, load_retarget_config
from dexhand.teleop.retarget.finger import FingerProblem
from dexhand.teleop.retarget.metrics import thumb_gaps_mm
from dexhand.teleop.retarget.retargeter import Retargeter
from dexhand.teleop.retarget.solver import GroupProblem
from dexhand.teleop.retarget.terms import Term

REPO = Path(__file__).resolve().parents[2]
LABELS = REPO / "dexhand" / "configs" / "retarget" / "human_hand_video_labels.yaml"

# A robot pinch: the pinch task's success gap (its pads-facing pinch holds its tips 9-17 mm
# apart: teleop/retarget/postures.py).
PINCH_MM = 1000.0 * PINCH_THRESHOLD_M


def _config(**overrides) -> RetargetConfig:
    """The packaged preset with a time cap that never binds on a loaded test machine."""
    cfg = load_retarget_config()
    cfg.max_time_ms = 1e4
    for key, value in overrides.items():
        setattr(cfg, key, value)
    cfg.validate()
    return cfg


@pytest.fixture(scope="module")
def real_keypoints(tracked_hand_video) -> np.ndarray:
    """MediaPipe keypoints of the shared video, tracked in this session (never a cached
    file: a tracker regression must show here)."""
    kp, _ = tracked_hand_video
    return np.asarray(kp, dtype=float)


@pytest.fixture(scope="module")
def real_solution(real_keypoints, hand_config):
    """The whole video retargeted once (about 1 s), shared by the real-data tests."""
    rt = Retargeter(_config(), hand_config)
    rt.calibrate(real_keypoints)
    q = np.array([rt.retarget(k) for k in real_keypoints])
    return rt, q


@pytest.fixture(scope="module")
def synthetic():
    from dexhand.people.synthetic_hand import SyntheticHand

    hand = SyntheticHand(seed=3)
    order = ["open", "pinch_index", "open", "pinch_middle", "fist", "pinch_ring", "fist", "open"]
    return hand.sequence(order, hold_s=0.8, transition_s=0.4, camera="random", noise_m=0.0005)


def _ranges(pairs) -> list[int]:
    return [t for a, b in pairs for t in range(a, b + 1)]


def test_lean_chain_matches_project_kinematics(hand_config):
    rng = np.random.default_rng(0)
    for spec in hand_config.chains:
        ck = ChainKinematics(spec)
        lean = LeanChain(ck, 1000.0)
        for q in rng.uniform(spec.lower, spec.upper, size=(5, 4)):
            frames = ck.frames(q)
            origins, axes = lean.fk(q.tolist())
            np.testing.assert_allclose(np.array(origins), 1000 * frames[:, :3, 3], atol=1e-9)
            np.testing.assert_allclose(
                np.array(axes), ck.signs[:, None] * frames[:4, :3, 2], atol=1e-12
            )


def full_objective(
    rt: Retargeter, kp_palm: np.ndarray, q: np.ndarray, q_prev: np.ndarray
) -> tuple[float, np.ndarray]:
    """The full 16-DoF eq. (1) objective (mm^2, pinch terms included) and its gradient: the
    sum of the group problems' objectives, at the retargeter's current alpha and hand size."""
    kp_palm = np.asarray(kp_palm, float)
    act = rt.activations(kp_palm)
    kp_mm = ((rt.alpha() * 1000.0) * kp_palm).tolist()
    total, grad = 0.0, np.zeros(16)
    for group, pinched in rt.builder.groups(act):
        prob = rt._problem(group)
        prob.terms = rt.builder.group_terms(group, pinched, kp_mm, act)
        prob.q_prev = np.concatenate([q_prev[rt.slices[n]] for n in group]).tolist()
        f, g = prob.value_and_grad(np.concatenate([q[rt.slices[n]] for n in group]).tolist())
        total += f
        for i, n in enumerate(group):
            grad[rt.slices[n]] = g[4 * i : 4 * i + 4]
    return total, grad


def _fd_check(prob: GroupProblem, x: np.ndarray, h: float = 1e-6) -> None:
    f, g = prob.value_and_grad(x.tolist())
    fd = np.zeros_like(x)
    for i in range(len(x)):
        e = np.zeros_like(x)
        e[i] = h
        fd[i] = (
            prob.value_and_grad((x + e).tolist())[0] - prob.value_and_grad((x - e).tolist())[0]
        ) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-4 * max(1.0, abs(f)) ** 0.5)
    f2, g2, _ = prob.gauss_newton(x.tolist())
    assert f2 == pytest.approx(f, rel=1e-12)
    np.testing.assert_allclose(g2, g, rtol=1e-10, atol=1e-9)


def test_objective_gradient_matches_finite_differences(hand_config, synthetic):
    rt = Retargeter(_config(), hand_config)
    kp = to_palm(synthetic.keypoints[40])
    kp_mm = (rt.alpha(kp) * 1000 * kp).tolist()
    rng = np.random.default_rng(1)
    groups = [(("index",), []), (("thumb",), []), (("thumb", "middle"), ["middle"])]
    for group, pinched in groups:
        prob = rt._problem(group)
        prob.terms = rt.builder.group_terms(group, pinched, kp_mm, {"middle": 0.6})
        lo, hi = prob.lower, prob.upper
        prob.q_prev = rng.uniform(lo, hi).tolist()
        for _ in range(3):
            _fd_check(prob, rng.uniform(lo, hi))
    # The full 16-DoF objective: sum of the groups, with the smoothness term in value and grad.
    q, q_prev = rng.uniform(rt.lower, rt.upper), rng.uniform(rt.lower, rt.upper)
    f, g = full_objective(rt, kp, q, q_prev)
    for i in (0, 5, 10, 15):
        e = np.zeros(16)
        e[i] = 1e-6
        fd = (
            full_objective(rt, kp, q + e, q_prev)[0] - full_objective(rt, kp, q - e, q_prev)[0]
        ) / 2e-6
        assert g[i] == pytest.approx(fd, rel=1e-5, abs=1e-3)
    f_far = full_objective(rt, kp, q, q_prev + 0.1)[0]
    assert f_far != pytest.approx(f)  # the value includes beta * ||q - q_prev||^2


def _finger_problems(rt: Retargeter, name: str, terms: list, q_prev: list):
    """The unrolled one-chain problem and the generic one, same chain, terms and q_prev."""
    sl = rt.slices[name]
    args = (rt.lower[sl], rt.upper[sl], rt.cfg)
    fast, generic = FingerProblem(rt.lean[name], *args), GroupProblem([rt.lean[name]], *args)
    for prob in (fast, generic):
        prob.terms, prob.q_prev = terms, list(q_prev)
    return fast, generic


def test_unrolled_finger_problem_matches_the_generic_group(hand_config, synthetic):
    rt = Retargeter(_config(phalanx=("mcp", "pip", "dip")), hand_config)
    kp = to_palm(synthetic.keypoints[40])
    kp_mm = (rt.alpha(kp) * 1000 * kp).tolist()
    rng = np.random.default_rng(4)
    for name in ("index", "thumb"):
        terms = rt.builder.chain_terms(name, kp_mm, 0)
        assert len(terms) == 4  # palm + three phalanx vectors
        sl = rt.slices[name]
        fast, generic = _finger_problems(rt, name, terms, rng.uniform(rt.lower[sl], rt.upper[sl]))
        for x in rng.uniform(rt.lower[sl], rt.upper[sl], size=(3, 4)).tolist():
            (f1, g1), (f2, g2) = fast.value_and_grad(x), generic.value_and_grad(x)
            assert f1 == pytest.approx(f2, rel=1e-12)
            np.testing.assert_allclose(g1, g2, rtol=1e-10, atol=1e-9)
            _, _, h1 = fast.gauss_newton(x)
            _, _, h2 = generic.gauss_newton(x)
            np.testing.assert_allclose(h1, h2, rtol=1e-10, atol=1e-8)
            fast._set_preconditioner(h1)
            generic._set_preconditioner(h2)
            m = np.array(generic.m_rows)  # M = L^-T: M^T H M = I
            np.testing.assert_allclose(m.T @ np.array(h2) @ m, np.eye(4), atol=1e-9)
            fast.center = generic.center = x
            y = rng.normal(size=4).tolist()
            np.testing.assert_allclose(fast._x_of(y), generic._x_of(y), rtol=1e-12)
            np.testing.assert_allclose(fast._gy(g1), generic._gy(g1), rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(fast._m_flat(), m.ravel(), rtol=1e-12, atol=1e-15)


def test_solve_reaches_the_bounded_optimum(hand_config):
    """Each finger solve lands within its stopping tolerance of a tightly converged SLSQP
    run on the plain joint angles, also when targets pull joints against their limits."""
    import nlopt

    rt = Retargeter(_config(), hand_config)
    rng = np.random.default_rng(5)
    for trial in range(12):
        name = ("index", "ring", "thumb")[trial % 3]
        sl = rt.slices[name]
        lo, hi = rt.lower[sl], rt.upper[sl]
        q_true = rng.uniform(lo - 0.4, hi + 0.4)  # often beyond a limit
        origins, _ = rt.lean[name].fk(q_true.tolist())
        tip, dip = np.array(origins[4]), np.array(origins[3])
        terms = [Term(1.0, *tip, 0, 4), Term(0.05, *(tip - dip), 0, 4, 0, 3)]
        x0 = np.clip(q_true + rng.normal(0, 0.15, 4), lo, hi).tolist()
        fast, generic = _finger_problems(rt, name, terms, x0)
        q, evals, ok = fast.solve(x0)
        assert ok and np.all(np.array(q) >= lo) and np.all(np.array(q) <= hi)

        def objective(x, grad, prob=generic):
            f, g = prob.value_and_grad(x.tolist())
            if grad.size:
                grad[:] = g
            return f

        ref = nlopt.opt(nlopt.LD_SLSQP, 4)
        ref.set_min_objective(objective)
        ref.set_lower_bounds(lo)
        ref.set_upper_bounds(hi)
        ref.set_xtol_abs(1e-10)
        ref.set_maxeval(2000)
        best = ref.optimize(np.array(x0))
        f_ref = generic.value_and_grad(best.tolist())[0]
        f_ours = generic.value_and_grad(q)[0]
        # Stopped when the Gauss-Newton model predicts less than the tolerance to gain; the
        # true gain may be up to about twice that here (the model is a local one).
        tol = max(rt.cfg.stop_decrease, rt.cfg.skip_decrease)
        assert f_ours <= f_ref + 2 * tol + 1e-6, (name, f_ours, f_ref)
        assert evals < 20


def test_converged_warm_start_skips_the_solver(hand_config, synthetic):
    """Fixed targets: the solves settle (each one's smoothness term pulls less), and once the
    warm start is a solution to tolerance the solver is not called and q is kept as is."""
    rt = Retargeter(_config(), hand_config)
    kp = to_palm(synthetic.keypoints[40])
    kp_mm = (rt.alpha(kp) * 1000 * kp).tolist()
    terms = rt.builder.chain_terms("middle", kp_mm, 0)
    q = [0.2, 0.0, 0.3, 0.2]
    fast, _ = _finger_problems(rt, "middle", terms, q)
    q_new, evals, ok = fast.solve(q)
    assert ok and evals >= 2 and fast.skipped == 0 and q_new != q
    for _ in range(40):
        q, (q_new, evals, ok) = q_new, fast.solve(q_new)
        if fast.skipped:
            break
    assert fast.skipped == 1 and evals == 1 and ok
    assert q_new == q  # the warm start itself


def test_outputs_stay_in_limits_and_finite(hand_config):
    rt = Retargeter(_config(), hand_config)
    rng = np.random.default_rng(2)
    for _ in range(40):  # arbitrary, unphysical keypoints
        q = rt.retarget(rng.normal(0, 0.1, size=(21, 3)))
        assert np.all(np.isfinite(q))
        assert np.all(q >= rt.lower - 1e-12) and np.all(q <= rt.upper + 1e-12)


def test_real_outputs_in_limits(real_solution):
    rt, q = real_solution
    assert np.all(np.isfinite(q))
    assert np.all(q >= rt.lower - 1e-12) and np.all(q <= rt.upper + 1e-12)
    assert rt.info.failures == 0


def test_lost_tracking_holds_previous_solution(hand_config, synthetic):
    rt = Retargeter(_config(), hand_config)
    q1 = rt.retarget(synthetic.keypoints[30])
    q2 = rt.retarget(np.full((21, 3), np.nan))
    assert not rt.info.detected
    np.testing.assert_array_equal(q1, q2)


def test_degenerate_keypoints_hold_previous_solution(hand_config, synthetic):
    """All keypoints on one point (no palm axes): no exception, the last solution is kept."""
    rt = Retargeter(_config(), hand_config)
    q1 = rt.retarget(synthetic.keypoints[30])
    q2 = rt.retarget(np.zeros((21, 3)))
    assert not rt.info.ok
    np.testing.assert_array_equal(q1, q2)


@pytest.mark.parametrize("mode", ["nan", "raise"])
def test_solver_failure_falls_back_to_previous(hand_config, synthetic, monkeypatch, mode):
    rt = Retargeter(_config(), hand_config)
    q1 = rt.retarget(synthetic.keypoints[30])

    def broken(self, y, grad):
        if mode == "raise":
            raise RuntimeError("solver blew up")
        if grad.size:
            grad[:] = np.nan
        return float("nan")

    monkeypatch.setattr(GroupProblem, "_nlopt_objective", broken)
    for prob in rt._problems.values():  # rebind the callbacks of the cached problems
        prob.opt.set_min_objective(prob._nlopt_objective)
    q2 = rt.retarget(synthetic.keypoints[70])
    assert np.all(np.isfinite(q2))
    assert rt.info.failures == 4 and not rt.info.ok  # every group failed and fell back
    np.testing.assert_allclose(q2, q1)


def test_time_cap_keeps_output_valid(hand_config, synthetic):
    rt = Retargeter(_config(max_time_ms=1e-3), hand_config)
    for kp in synthetic.keypoints[:10]:
        q = rt.retarget(kp)
        assert np.all(np.isfinite(q)) and np.all(q >= rt.lower) and np.all(q <= rt.upper)
    assert rt.info.timeouts > 0


def test_rigid_motion_and_mirror_invariance(hand_config, synthetic):
    from scipy.spatial.transform import Rotation

    kp = synthetic.keypoints[:60]
    rot = Rotation.from_euler("xyz", [40, -75, 130], degrees=True).as_matrix()
    moved = kp @ rot.T + np.array([0.3, -0.2, 1.1])
    mirrored = kp * np.array([-1.0, 1.0, 1.0])  # the same gesture made by a left hand
    runs = []
    for seq, hand in ((kp, "right"), (moved, "right"), (mirrored, "left")):
        rt = Retargeter(_config(), hand_config)
        runs.append(np.array([rt.retarget(k, hand) for k in seq]))
    # Equal up to round-off amplified by the solver tolerances (1e-4 rad = 0.006 deg).
    np.testing.assert_allclose(runs[1], runs[0], atol=1e-4)
    np.testing.assert_allclose(runs[2], runs[0], atol=1e-4)
    assert np.ptp(runs[0], axis=0).max() > 0.5  # the gestures really move the hand


def test_synthetic_pinches_close_and_open_hands_stay_open(hand_config, synthetic):
    rt = Retargeter(_config(), hand_config)
    q = np.array([rt.retarget(k) for k in synthetic.keypoints])
    gaps = thumb_gaps_mm(q, rt)
    labels = np.array(synthetic.labels)
    for finger in ("index", "middle", "ring"):
        held = np.where(labels == f"pinch_{finger}")[0][3:]  # after the transition settles
        assert np.mean(gaps[finger][held] < PINCH_MM) >= 0.9, finger
    open_frames = np.where(labels == "open")[0][3:]
    assert min(gaps[f][open_frames].min() for f in gaps) > 30.0
    fist = np.where(labels == "fist")[0][3:]  # a fist right after a pinch releases it
    assert min(gaps[f][fist].min() for f in gaps) > 15.0


def test_fist_is_not_a_pinch(synthetic):
    from dexhand.people.synthetic_hand import SyntheticHand

    th = PinchThresholds()
    for seed in range(4):
        hand = SyntheticHand(seed=seed)
        assert max(pinch_activations(hand.keypoints("fist"), th).values()) == 0.0
        assert max(pinch_activations(hand.keypoints("open"), th).values()) == 0.0
        for finger in ("index", "middle", "ring"):
            act = pinch_activations(hand.keypoints(f"pinch_{finger}"), th)
            assert act[finger] == 1.0 and sum(act.values()) == 1.0


def test_real_video_pinches_close(real_solution):
    rt, q = real_solution
    labels = yaml.safe_load(LABELS.read_text())
    gaps = thumb_gaps_mm(q, rt)
    for finger, (a, b) in labels["pinches"].items():
        assert np.mean(gaps[finger][a : b + 1] < PINCH_MM) >= 0.9, finger
    open_frames = _ranges(labels["open"])
    assert min(gaps[f][open_frames].min() for f in gaps) > 30.0
    fist = _ranges(labels["fist"])
    assert min(gaps[f][fist].min() for f in gaps) > 15.0


def test_alpha_defaults_to_hand_size_ratio_and_can_be_overridden(hand_config, synthetic):
    rt = Retargeter(_config(), hand_config)
    size = rt.calibrate(synthetic.keypoints)
    assert rt.alpha() == pytest.approx(rt.robot_size_mm / (1000 * size))
    assert 1.3 < rt.alpha() < 1.9  # the robot is about 1.6x a human hand
    fixed = Retargeter(_config(alpha=1.2), hand_config)
    fixed.retarget(synthetic.keypoints[0])
    assert fixed.info.alpha == 1.2


def test_config_errors_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="unknown settings.*'betta'"):
        RetargetConfig.from_dict({"betta": 1.0})
    with pytest.raises(ValueError, match="phalanx.*'knuckle'"):
        RetargetConfig.from_dict({"phalanx": ["knuckle"]})
    with pytest.raises(ValueError, match="alpha must be a positive number"):
        RetargetConfig.from_dict({"alpha": -1.0})
    with pytest.raises(ValueError, match="pinch_thresholds"):
        RetargetConfig.from_dict({"pinch_thresholds": {"close": 0.5, "open": 0.2}})
    bad = tmp_path / "bad.yaml"
    bad.write_text("retargeter: [1, 2]\n")
    with pytest.raises(ValueError, match="expected a mapping"):
        RetargetConfig.from_yaml(bad)
    with pytest.raises(FileNotFoundError, match="not found"):
        RetargetConfig.from_yaml(tmp_path / "missing.yaml")
    assert load_retarget_config().to_dict()["phalanx"] == ["dip"]


def test_retarget_command_writes_angles_and_stats(tmp_path, synthetic, capsys):
    from dexhand.lerobot_ext.cli import main

    kp = synthetic.keypoints[:20].copy()
    kp[5] = np.nan  # a lost frame
    src, out = tmp_path / "kp.npy", tmp_path / "q" / "Q.npy"
    np.save(src, kp)
    assert main(["retarget", "--input", str(src), "--output", str(out)]) == 0
    q = np.load(out)
    meta = json.loads(Path(f"{out}.json").read_text())
    assert q.shape == (20, 16)
    rt = Retargeter(_config())
    assert meta["joints"] == rt.joint_names and meta["joints"][0] == "index_mcp_flex"
    assert len(meta["ms_per_frame"]) == 20 and len(meta["evaluations"]) == 20
    assert meta["evaluations"][5] == 0 and not meta["detected"][5]
    np.testing.assert_array_equal(q[5], q[4])
    assert np.all(q >= np.degrees(rt.lower) - 1e-9) and np.all(q <= np.degrees(rt.upper) + 1e-9)
    np.save(src, np.zeros((4, 16)))
    assert main(["retarget", "--input", str(src), "--output", str(out)]) == 2
    assert "expected keypoints of shape (T, 21, 3)" in capsys.readouterr().err
    assert not math.isnan(meta["alpha"])
