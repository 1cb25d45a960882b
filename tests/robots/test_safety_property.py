"""The safety contract (dexhand.robots.safety) as properties over random limits, poses, commands.

Random joint limits, references (the present pose or the previous goal) inside and outside
them, step limits and targets, checked against an oracle written here from the contract's
words, not from the code: the command is within one step of the reference; once the reference
is inside the limits the command is too; from outside, the command is exactly one step closer
to the limits, or inside them when one step reaches them (never a jump to the limit, issue 10);
within those bounds it is the point nearest the target. Then the same through the three
devices: ``dexhand_sim``, the ``dexhand`` env and the ``dexhand`` bus robot on the emulator
(servo goals read from the emulator's registers through its own mounting, a few examples: each
starts an emulator and connects).
"""

from __future__ import annotations

import copy
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dexhand.robots.model.hand_config import default_config_path, load_hand_config
from dexhand.robots.safety import pick_tick, safe_command

EPS = 1e-9  # degrees: float noise only


def oracle_window(ref: float, lower: float, upper: float, step: float | None):
    """The allowed commands ``[lo, hi]``: within ``step`` of ``ref`` and no further outside the
    limits than ``max(0, distance(ref) - step)`` (the contract, restated independently)."""
    if step is None:
        return lower, upper
    outside = max(lower - ref, ref - upper, 0.0)
    slack = max(0.0, outside - step)
    return max(ref - step, lower - slack), min(ref + step, upper + slack)


def distance_outside(x: float, lower: float, upper: float) -> float:
    return max(lower - x, x - upper, 0.0)


def check_command(cmd, ref, target, lower, upper, step, tol=EPS, grid=0.0) -> None:
    """Every clause of the contract for one joint; ``grid``: the tick size of a quantised
    command (the nearest-to-target clause then holds within one tick)."""
    if step is not None:
        assert abs(cmd - ref) <= step + tol, (cmd, ref, step)  # rule 3, from any reference
    d_ref = distance_outside(ref, lower, upper)
    if d_ref == 0.0:
        assert lower - tol <= cmd <= upper + tol, (cmd, lower, upper)  # never leaves
    else:
        expected = max(0.0, d_ref - step) if step is not None else 0.0
        assert distance_outside(cmd, lower, upper) <= expected + grid + tol, (cmd, ref, step)
    lo, hi = oracle_window(ref, lower, upper, step)
    assert abs(cmd - min(max(target, lo), hi)) <= grid + tol, (cmd, target, lo, hi)


# -- strategies -------------------------------------------------------------------------------
angles = st.floats(-170.0, 170.0, allow_nan=False)
steps = st.one_of(st.none(), st.floats(0.05, 60.0))


@st.composite
def joint_cases(draw, n: int | None = None):
    """(lower, upper, reference, target) arrays for ``n`` joints, references placed inside,
    at, just outside and far outside the limits."""
    n = n if n is not None else draw(st.integers(1, 16))
    rows = []
    for _ in range(n):
        lower = draw(st.floats(-150.0, 140.0))
        upper = min(180.0, lower + draw(st.floats(0.5, 200.0)))
        where = draw(st.sampled_from(["inside", "at", "below", "above"]))
        if where == "inside":
            ref = draw(st.floats(lower, upper))
        elif where == "at":
            ref = draw(st.sampled_from([lower, upper]))
        elif where == "below":
            ref = lower - draw(st.floats(1e-6, 250.0))
        else:
            ref = upper + draw(st.floats(1e-6, 250.0))
        target = draw(st.one_of(angles, st.floats(-400.0, 400.0), st.just(ref)))
        rows.append((lower, upper, ref, target))
    return tuple(np.array(col, dtype=float) for col in zip(*rows, strict=True))


# -- the safety function ----------------------------------------------------------------------
@settings(max_examples=300, deadline=None)
@given(case=joint_cases(), step=steps)
def test_safe_command_holds_the_contract(case, step):
    lower, upper, ref, target = case
    cmd = safe_command(target, ref, lower, upper, step)
    for k in range(len(cmd)):
        check_command(cmd[k], ref[k], target[k], lower[k], upper[k], step)


@settings(max_examples=100, deadline=None)
@given(case=joint_cases(), step=st.floats(0.5, 60.0))
def test_from_outside_one_step_per_command_then_never_out(case, step):
    """Commands chained from the previous goal: the distance outside the limits falls by one
    step per command until inside, then stays zero, whatever the targets."""
    lower, upper, ref, target = case
    goal = ref.copy()
    rng = np.random.default_rng(0)
    for _ in range(int(250 / step) + 3):
        before = np.maximum(np.maximum(lower - goal, goal - upper), 0.0)
        wanted = np.where(rng.random(len(goal)) < 0.5, target, rng.uniform(-400, 400, len(goal)))
        prev, goal = goal, safe_command(wanted, goal, lower, upper, step)
        assert np.all(np.abs(goal - prev) <= step + 1e-9)  # no jump, from inside or out
        after = np.maximum(np.maximum(lower - goal, goal - upper), 0.0)
        assert np.all(after <= np.maximum(before - step, 0.0) + 1e-6)
    assert np.all((goal >= lower - 1e-6) & (goal <= upper + 1e-6))


# -- quantised to servo ticks (the bus robot) -------------------------------------------------
@st.composite
def tick_cases(draw):
    ticks_per_deg = draw(st.sampled_from([4096 / 360, 1024 / 300, 4096 / 360 * 0.5]))
    sign = draw(st.sampled_from([1, -1]))
    center = draw(st.integers(1500, 2500)) + draw(st.sampled_from([0.0, 0.5]))
    lower = draw(st.floats(-100.0, 80.0))
    upper = min(120.0, lower + draw(st.floats(0.5, 150.0)))
    tick_deg = 1.0 / ticks_per_deg
    # The reference is a tick, as the robot's goal and its present position are.
    # A goal or present position is inside the calibrated range (0..4095 here).
    span = 170 * ticks_per_deg
    ref_tick = draw(st.integers(max(0, int(center - span)), min(4095, int(center + span))))
    target = draw(st.floats(-300.0, 300.0))
    return ticks_per_deg, sign, center, lower, upper, tick_deg, ref_tick, target


@settings(max_examples=400, deadline=None)
@given(case=tick_cases(), step=steps)
def test_tick_rounding_keeps_the_contract(case, step):
    """On the tick grid: the step and the never-leave clause hold exactly (the reference is a
    tick); the rest within one tick. The 0.08 degree overshoot past a limit of issue 10 came
    from rounding a window narrower than a tick outward."""
    tpd, sign, center, lower, upper, tick_deg, ref_tick, target = case

    def to_deg(t: int) -> float:
        return sign * (t - center) / tpd

    ref = to_deg(ref_tick)
    lo, hi = safe_command(np.array([-1e9, 1e9]), np.full(2, ref), lower, upper, step)
    goal = min(max(target, lo), hi)
    t_range = (0, 4095)
    tick = pick_tick(goal, lo, hi, ref, to_deg, lambda d: center + sign * d * tpd, t_range)
    cmd = to_deg(tick)
    check_command(cmd, ref, target, lower, upper, step, grid=tick_deg + EPS)
    window_ticks = [t for t in range(*t_range) if lo - EPS <= to_deg(t) <= hi + EPS]
    if window_ticks:  # the nearest tick inside the window, found by brute force
        best = min(abs(to_deg(t) - goal) for t in window_ticks)
        assert abs(cmd - goal) <= best + EPS


@settings(max_examples=200, deadline=None)
@given(cases=st.lists(tick_cases(), min_size=1, max_size=16), step=steps)
def test_the_robots_one_pass_quantiser_picks_the_ticks_of_the_joint_maps(cases, step):
    """``TickMaps`` (all joints at once, what ``DexHand.send_action`` uses) gives exactly the
    ticks of ``JointMap.to_ticks`` joint by joint, windows narrower than a tick included."""
    from dexhand.robots.real.calibration import JointMap, TickMaps

    joints = [
        JointMap(f"j{k}", k + 1, sign, center, tpd, 0, 4095, lower, upper)
        for k, (tpd, sign, center, lower, upper, *_) in enumerate(cases)
    ]
    refs = np.array([j.to_deg(c[6]) for j, c in zip(joints, cases, strict=True)])
    windows = [
        safe_command(np.array([-1e9, 1e9]), np.full(2, ref), j.lower_deg, j.upper_deg, step)
        for j, ref in zip(joints, refs, strict=True)
    ]
    lo, hi = (np.array(side) for side in zip(*windows, strict=True))
    goals = np.clip(np.array([c[7] for c in cases]), lo, hi)
    ticks = TickMaps(joints).to_ticks(goals, lo, hi, refs)
    expected = [j.to_ticks(goals[k], lo[k], hi[k], refs[k]) for k, j in enumerate(joints)]
    assert ticks.tolist() == expected


# -- through the devices ----------------------------------------------------------------------
def narrowed_config(directory: Path, rng: np.random.Generator) -> Path:
    """A hand config whose limits are a random sub-range of the packaged ones (so that the
    emulator's calibration still covers them and poses outside them are reachable)."""
    raw = yaml.safe_load(default_config_path().read_text())
    data = copy.deepcopy(raw)
    for chain in ("finger", "thumb"):
        pairs = []
        for lo, hi in raw["limits"][chain]:
            a, b = sorted(rng.uniform(lo, hi, 2))
            if b - a < 5.0:
                a, b = lo, hi
            pairs.append([round(float(a), 3), round(float(b), 3)])
        data["limits"][chain] = pairs
    path = directory / "narrow.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _outside_pose(lower, upper, full_lower, full_upper, rng) -> np.ndarray:
    """Per joint: inside the config's limits, or outside them within the packaged range."""
    pose = rng.uniform(lower, upper)
    for k in range(len(pose)):
        side = rng.integers(3)
        if side == 1 and lower[k] - full_lower[k] > 0.5:
            pose[k] = rng.uniform(full_lower[k], lower[k] - 0.1)
        elif side == 2 and full_upper[k] - upper[k] > 0.5:
            pose[k] = rng.uniform(upper[k] + 0.1, full_upper[k])
    return pose


FULL = load_hand_config()
FULL_LOWER, FULL_UPPER = np.degrees(FULL.lower), np.degrees(FULL.upper)


@settings(max_examples=8, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    seed=st.integers(0, 2**31),
    step=st.one_of(st.none(), st.floats(0.5, 40.0)),
    reference=st.sampled_from(["present_position", "previous_goal"]),
)
def test_dexhand_sim_holds_the_contract(seed, step, reference):
    from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig

    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = narrowed_config(Path(tmp), rng)
        robot = DexHandSim(
            DexHandSimConfig(
                calibration_dir=Path(tmp),
                hand_config=path,
                max_relative_target=step,
                step_reference=reference,
            )
        )
        robot.connect()
        try:
            lower, upper = robot.lower_deg, robot.upper_deg
            sim = robot.sim
            for _ in range(3):
                ref = _outside_pose(lower, upper, FULL_LOWER, FULL_UPPER, rng)
                # Put the present pose (or the previous goal) there, bypassing every clamp.
                if reference == "present_position":
                    sim.data.qpos[sim.qadr] = np.radians(ref)
                else:
                    sim.data.ctrl[sim.act] = np.radians(ref)
                target = rng.uniform(-200, 200, len(ref))
                names = robot.joint_names
                sent = robot.send_action(
                    {f"{n}.pos": float(v) for n, v in zip(names, target, strict=True)}
                )
                cmd = np.array([sent[f"{n}.pos"] for n in names])
                np.testing.assert_allclose(np.degrees(sim.target), cmd, atol=1e-9)
                for k in range(len(cmd)):
                    check_command(cmd[k], ref[k], target[k], lower[k], upper[k], step, tol=1e-6)
        finally:
            robot.disconnect()


@settings(max_examples=4, deadline=None, suppress_health_check=list(HealthCheck))
@given(seed=st.integers(0, 2**31), step=st.floats(0.5, 40.0))
def test_dexhand_env_holds_the_contract(seed, step):
    from dexhand.envs.hand_env import DexHandEnv

    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = narrowed_config(Path(tmp), rng)
        env = DexHandEnv(
            task="pinch_index", render_mode=None, hand_config=path, max_relative_target=step
        )
        try:
            env.reset(seed=0)
            lower, upper = env.lower_deg, env.upper_deg
            for _ in range(3):
                ref = _outside_pose(lower, upper, FULL_LOWER, FULL_UPPER, rng)
                env.sim.data.qpos[env.sim.qadr] = np.radians(ref)  # present_position default
                target = rng.uniform(-200, 200, len(ref))
                env.step(target.astype(np.float32))
                cmd = np.degrees(env.sim.target)
                target32 = target.astype(np.float32).astype(float)
                for k in range(len(cmd)):
                    check_command(cmd[k], ref[k], target32[k], lower[k], upper[k], step, tol=1e-6)
        finally:
            env.close()


@pytest.mark.parametrize("protocol", ["feetech-sts", "dynamixel"])
@settings(max_examples=4, deadline=None, suppress_health_check=list(HealthCheck))
@given(seed=st.integers(0, 2**31), step=st.floats(1.0, 30.0))
def test_dexhand_on_the_emulator_holds_the_contract(protocol, seed, step):
    """A narrowed hand config with the servos outside its limits at connect: the goals written
    move toward the limits by one step per command (one tick of rounding), never jump; once
    inside, never out."""
    from bus_fixtures import goal_deg_to_the_tick, write_true_calibration

    from dexhand.robots.bus.emulator import ServoEmulator
    from dexhand.robots.real.dexhand_robot import DexHand, DexHandConfig

    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as tmp, ServoEmulator(protocol) as emu:
        tmp = Path(tmp)
        path = narrowed_config(tmp, rng)
        narrow = load_hand_config(path)
        lower, upper = np.degrees(narrow.lower), np.degrees(narrow.upper)
        emu.set_joint_angles_deg(_outside_pose(lower, upper, FULL_LOWER, FULL_UPPER, rng))
        write_true_calibration(emu, tmp, "prop")
        robot = DexHand(
            DexHandConfig(
                port=emu.port,
                protocol=protocol,
                id="prop",
                calibration_dir=tmp,
                hand_config=path,
                max_relative_target=step,
            )
        )
        robot.connect()
        tick = 1.0 / emu.layout.ticks_per_deg
        try:
            prev = goal_deg_to_the_tick(emu)
            names = robot.hand.joint_names
            for _ in range(int(math.ceil(180 / step)) + 2):
                target = rng.uniform(-200, 200, len(names))
                robot.send_action(
                    {f"{n}.pos": float(v) for n, v in zip(names, target, strict=True)}
                )
                robot.get_observation()  # the broadcast write is handled once a read returns
                goal = goal_deg_to_the_tick(emu)
                for k in range(len(goal)):
                    check_command(goal[k], prev[k], target[k], lower[k], upper[k], step,
                                  tol=1e-9, grid=tick)  # fmt: skip
                prev = goal
            assert np.all((prev >= lower - EPS) & (prev <= upper + EPS))  # all inside by now
        finally:
            robot.disconnect()
