"""The object tasks (grasp_hold, pinch_object): success rules, per-episode seeded scenes, the
experts against the blind baseline, and the same scene in the env and in dexhand_sim."""

from __future__ import annotations

from dataclasses import dataclass

import draccus
import numpy as np
import pytest
from lerobot.envs import EnvConfig
from lerobot.robots import RobotConfig

from dexhand.envs import DexHandEnv, DexHandEnvConfig, ScriptedExpert
from dexhand.envs.baselines import OpenLoop, expert_actions, mean_demonstration
from dexhand.envs.object_experts import pinch_object_poses, pinch_trajectory
from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig

# Pass/fail constants, from the task spec (tasks.py docstring), not imported from the code.
GRASP_DRIFT_MM = 20.0  # grasp_hold: the object's centre stays within 20 mm of its start ...
PINCH_DRIFT_MM = 15.0  # pinch_object: ... within 15 mm, touched by thumb + called finger only
HOLD = 10  # for 10 consecutive steps once the turn (steps 45-60) is done
TURN_DONE_STEP = 45 + 15
EPISODE_STEPS = 150
STATE_DIM = 32  # 24 of the suite + shape one-hot 3, size 3, object-task one-hot 2
SHAPES = ("cube", "sphere", "cylinder")
FINGERS = ("index", "middle", "ring")
OBJECT_TASKS = ("grasp_hold", "pinch_object")


def _episode(env: DexHandEnv, act, seed: int) -> tuple[bool, int]:
    """(succeeded, steps) of one episode from reset(seed)."""
    if hasattr(act, "reset"):
        act.reset()
    obs, _ = env.reset(seed=seed)
    for step in range(1, EPISODE_STEPS + 1):
        obs, _, terminated, truncated, info = env.step(act(obs))
        if info["is_success"]:
            return True, step
        if terminated or truncated:
            break
    return False, step


@pytest.fixture(scope="module")
def envs():
    made = {t: DexHandEnv(t) for t in OBJECT_TASKS}
    yield made
    for env in made.values():
        env.close()


def _open(obs):
    return np.zeros(16, np.float32)


@pytest.mark.parametrize("task", OBJECT_TASKS)
def test_expert_succeeds_and_open_hand_fails(envs, task):
    env = envs[task]
    expert = ScriptedExpert(task, env.hand)
    limit_mm = GRASP_DRIFT_MM if task == "grasp_hold" else PINCH_DRIFT_MM
    for seed in (3, 4):
        success, steps = _episode(env, expert, seed)
        # Succeeds exactly when the rule can first hold: 10 steps after the turn is done.
        assert success and steps == TURN_DONE_STEP + HOLD - 1
        assert env.sim.model.opt.gravity[0] == pytest.approx(9.81)  # palm down by then
        assert 1000 * np.linalg.norm(env.objects.pose()[0] - env.objects.start) <= limit_mm
        success, steps = _episode(env, _open, seed)
        assert not success and steps == EPISODE_STEPS
        assert np.linalg.norm(env.objects.pose()[0] - env.objects.start) > 0.1  # it fell


def _placed(env: DexHandEnv, offset_mm: float, touching: set[str] | None = None) -> None:
    """From now on the env sees the object ``offset_mm`` from its start (and ``touching``)."""
    start, quat = env.objects.pose()
    placed = start + offset_mm / 1000 * np.array([1.0, -2.0, 2.0]) / 3.0
    env._cube_pose = lambda: (placed.copy(), quat.copy())
    if touching is not None:
        env.objects.touching = lambda: set(touching)


def _first_success(env: DexHandEnv, steps: int) -> int | None:
    action = np.degrees(env.sim.q).astype(np.float32)
    for step in range(1, steps + 1):
        if env.step(action)[4]["is_success"]:
            return step
    return None


@pytest.mark.parametrize("drift_mm, succeeds", [(19.0, True), (21.0, False)])
def test_grasp_hold_truth_table_at_its_boundary(drift_mm, succeeds):
    env = DexHandEnv("grasp_hold", terminate_on_success=False)
    env.reset(seed=1)
    _placed(env, drift_mm)
    expected = TURN_DONE_STEP + HOLD - 1 if succeeds else None
    assert _first_success(env, TURN_DONE_STEP + HOLD + 5) == expected
    env.close()


@pytest.mark.parametrize(
    "drift_mm, touching, succeeds",
    [
        (14.0, {"called", "thumb"}, True),
        (16.0, {"called", "thumb"}, False),  # drifted too far
        (14.0, {"called", "thumb", "other"}, False),  # a second finger in the pinch
        (14.0, {"other", "thumb"}, False),  # the wrong finger
        (14.0, {"called"}, False),  # not against the thumb
    ],
)
def test_pinch_object_truth_table(drift_mm, touching, succeeds):
    env = DexHandEnv("pinch_object", terminate_on_success=False)
    env.reset(seed=2)
    called = env.scene_object.finger
    other = next(f for f in FINGERS if f != called)
    names = {"called": called, "other": other, "thumb": "thumb"}
    _placed(env, drift_mm, {names[t] for t in touching})
    expected = TURN_DONE_STEP + HOLD - 1 if succeeds else None
    assert _first_success(env, TURN_DONE_STEP + HOLD + 5) == expected
    env.close()


def test_pinch_with_the_wrong_finger_fails_in_the_physics():
    """Seed 0's cube is held out where the ring is called for; the index pinches it against
    the thumb and holds it through the turn, and that does not count."""
    env = DexHandEnv("pinch_object", terminate_on_success=False)
    env.reset(seed=0)
    obj, start = env.scene_object, np.degrees(env.sim.q)
    assert obj.finger == "ring"
    goal = next(pinch_object_poses(env.hand, obj, "index"))
    plan = pinch_trajectory(start, goal, EPISODE_STEPS)
    env.reset(seed=0)
    success = False
    for step in range(TURN_DONE_STEP + HOLD + 5):
        success |= env.step(plan[step].astype(np.float32))[4]["is_success"]
    drift_mm = 1000 * np.linalg.norm(env.objects.pose()[0] - env.objects.start)
    assert drift_mm < PINCH_DRIFT_MM and env.objects.touching() == {"index", "thumb"}  # held
    assert not success
    env.close()


def _active_geom(env: DexHandEnv) -> tuple[str, np.ndarray]:
    """The shape and MuJoCo size of the object geom that collides (read from the model)."""
    m = env.sim.model
    (shape,) = [s for s, g in env.objects.geoms.items() if m.geom_contype[g]]
    return shape, m.geom_size[env.objects.geoms[shape]].copy()


@pytest.mark.parametrize("task", OBJECT_TASKS)
def test_scene_is_seeded_and_redrawn_every_episode(envs, task):
    env = envs[task]
    a, _ = env.reset(seed=11)
    img_a = env.render()
    b, _ = env.reset(seed=11)
    assert np.array_equal(a["environment_state"], b["environment_state"])
    assert np.array_equal(img_a, env.render())  # the same scene, pixel for pixel
    c, _ = env.reset(seed=12)
    assert not np.allclose(a["environment_state"][16:], c["environment_state"][16:])
    d, _ = env.reset()  # no seed: the next episode still differs
    assert not np.allclose(c["environment_state"][16:], d["environment_state"][16:])
    shapes, sizes, places, fingers = set(), [], [], set()
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        state = obs["environment_state"]
        assert state.shape == (STATE_DIM,)
        shape, size = _active_geom(env)
        # The observation tells what the model simulates: shape one-hot, extents, pose.
        assert SHAPES[int(np.argmax(state[24:27]))] == shape and state[24:27].sum() == 1
        half = {"cube": size, "sphere": size[[0, 0, 0]], "cylinder": size[[0, 0, 1]]}[shape]
        assert np.allclose(state[27:30], 2 * half, atol=1e-6)
        assert np.allclose(state[16:19], env.sim.data.xpos[env.objects.body], atol=1e-6)
        assert state[30:32].tolist() == ([1, 0] if task == "grasp_hold" else [0, 1])
        assert state[12:16].tolist() == [0, 0, 0, 0]  # the suite's one-hot: not one of those
        shapes.add(shape)
        sizes.append(state[27])
        places.append(state[16:19])
        fingers.add(env.scene_object.finger)
    places = np.array(places)
    if task == "grasp_hold":
        assert shapes == set(SHAPES)
        assert min(sizes) < 0.034 and max(sizes) > 0.05  # about 30-60 mm
        assert np.ptp(places[:, 1]) > 0.04 and np.ptp(places[:, 2]) > 0.03  # across the palm
        # Resting on the palm face (x = 12 mm), at the start.
        assert np.all(np.abs(places[:, 0] - (0.012 + np.array(sizes) / 2)) < 0.002)
    else:
        assert shapes == {"cube"} and fingers == set(FINGERS)
        assert min(sizes) < 0.013 and max(sizes) > 0.022 and max(sizes) <= 0.025
    assert len({tuple(np.round(p, 6)) for p in places}) == 40  # every episode its own


def test_objects_rest_on_the_palm_and_fall_freely(envs):
    """Any size rests on the palm face (x = 12 mm) without sinking in, and a let-go cube falls
    at g: the physics follows each episode's size and mass."""
    env = envs["grasp_hold"]
    sizes = []
    for seed in range(30):
        env.reset(seed=seed)
        for _ in range(10):
            env.sim.tick()
        x = env.objects.pose()[0][0]
        sizes.append(env.scene_object.size[0])
        assert abs(x - (0.012 + sizes[-1] / 2)) < 0.001
    assert max(sizes) > 0.05  # large ones among them
    env = envs["pinch_object"]
    env.reset(seed=0)
    env.objects.apply_schedule(45)  # let go, palm up: gravity -x
    v0 = env.sim.data.qvel[env.objects.dadr]
    env.sim.tick()  # one 1/30 s tick, nothing touching the cube
    dv = env.sim.data.qvel[env.objects.dadr] - v0
    assert dv == pytest.approx(-9.81 / 30, rel=0.02)


def test_pixels_show_the_object():
    env = DexHandEnv("grasp_hold", obs_type="pixels_agent_pos", init_noise_deg=0.0)
    imgs = [env.reset(seed=s)[0]["pixels"]["front"].astype(int) for s in (0, 1)]
    assert np.abs(imgs[0] - imgs[1]).sum(-1).astype(bool).mean() > 0.01  # >1 % of pixels
    env.close()


@pytest.mark.parametrize("task", OBJECT_TASKS)
def test_expert_beats_the_blind_baseline(envs, task):
    """The mean of 6 expert demonstrations, replayed open loop, against the expert on 6 other
    seeds: where the object varies, a fixed trajectory does not do."""
    blind = OpenLoop(mean_demonstration(expert_actions(task, range(6))))
    assert blind.trajectory.shape == (EPISODE_STEPS, 16)
    env = envs[task]
    expert = ScriptedExpert(task, env.hand)
    seeds = range(100, 106)
    expert_ok = sum(_episode(env, expert, s)[0] for s in seeds)
    blind_ok = sum(_episode(env, blind, s)[0] for s in seeds)
    assert expert_ok == 6 and blind_ok <= 2


def _sim(task: str, seed: int, camera: str | None = None) -> DexHandSim:
    robot = DexHandSim(DexHandSimConfig(task=task, scene_seed=seed, camera=camera))
    robot.connect()
    return robot


@pytest.mark.parametrize("task", OBJECT_TASKS)
def test_dexhand_sim_draws_the_envs_scene_per_episode(task):
    """Episode k of dexhand_sim (scene_seed S) is the env's reset(seed=S + k): the same object,
    environment state and camera image; each episode its own object."""
    env = DexHandEnv(task, obs_type="pixels_agent_pos", init_noise_deg=0.0, camera="palm")
    robot = _sim(task, 50, camera="palm")
    try:
        seen = []
        for k in range(3):
            if k:
                robot.send_action({})  # a tick of the episode, then the next one starts
                robot.start_episode()
            assert robot.episode_index == k
            obs, _ = env.reset(seed=50 + k)
            assert robot.scene_object == env.scene_object
            assert np.array_equal(robot.environment_state(), obs["environment_state"])
            assert np.array_equal(robot.get_observation()["palm"], obs["pixels"]["palm"])
            seen.append(robot.scene_object)
        assert len(set(seen)) == 3
        robot.start_episode()  # at an episode's start (no tick yet): the same episode
        assert robot.episode_index == 2
    finally:
        robot.disconnect()
        env.close()


def test_dexhand_sim_runs_the_task_schedule_like_the_env():
    """The same actions on both: the object ends where the env's ends (turn, let-go, physics)."""
    env = DexHandEnv("pinch_object", init_noise_deg=0.0, terminate_on_success=False)
    robot = _sim("pinch_object", 8)
    try:
        obs, _ = env.reset(seed=8)
        expert = ScriptedExpert("pinch_object", env.hand)
        names = robot.joint_names
        for _ in range(TURN_DONE_STEP + HOLD):
            action = expert(obs)
            obs, *_ = env.step(action)
            robot.send_action({f"{n}.pos": float(v) for n, v in zip(names, action, strict=True)})
        assert robot.sim.model.opt.gravity[0] == pytest.approx(9.81)
        assert np.allclose(robot.environment_state(), obs["environment_state"], atol=1e-6)
    finally:
        robot.disconnect()
        env.close()


def test_task_options_parse_and_bad_ones_are_clear():
    @dataclass
    class Wrapper:
        env: EnvConfig

    cfg = draccus.parse(Wrapper, args=["--env.type=dexhand", "--env.task=grasp_hold"]).env
    assert cfg.features["environment_state"].shape == (STATE_DIM,)
    assert DexHandEnvConfig(task="pinch_ring").features["environment_state"].shape == (24,)
    with pytest.raises(ValueError, match="different sizes"):
        DexHandEnvConfig(task="pinch_index,grasp_hold")

    @dataclass
    class RobotWrapper:
        robot: RobotConfig

    args = ["--robot.type=dexhand_sim", "--robot.task=pinch_object", "--robot.scene_seed=9"]
    robot = draccus.parse(RobotWrapper, args=args).robot
    assert robot.task == "pinch_object" and robot.scene_seed == 9
    with pytest.raises(ValueError, match="no dexhand_sim scene"):
        DexHandSimConfig(task="pinch_index")


def test_lerobot_record_redraws_the_scene_at_every_episode(tmp_path):
    """lerobot-record (in this process, on a virtual clock) on dexhand_sim with a task: each
    recorded episode starts with the env's scene of seed scene_seed + episode index (its
    first camera frame equals the env's reset image), and the episodes differ."""
    from pipeline_fixtures import record_args, require_lerobot_datasets, run_native, virtual_clock

    require_lerobot_datasets()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "objects"
    extra = {
        "robot.task": "grasp_hold",
        "robot.scene_seed": 40,
        "robot.camera": "front",
        "dataset.video": "false",
        "dataset.reset_time_s": 0.1,  # a reset phase between episodes keeps the old scene
    }
    with virtual_clock(30):
        run_native("record", record_args(root, "grasp_hold", episodes=3, seconds=0.2, **extra))
    ds = LeRobotDataset(f"local/{root.name}", root=root)
    assert ds.num_episodes == 3
    env = DexHandEnv("grasp_hold", obs_type="pixels_agent_pos", init_noise_deg=0.0)
    starts = ds.meta.episodes["dataset_from_index"]
    firsts = []
    for k in range(3):
        frame = ds[int(starts[k])]
        image = (frame["observation.images.front"].permute(1, 2, 0).numpy() * 255).round()
        obs, _ = env.reset(seed=40 + k)
        assert np.array_equal(image.astype(np.uint8), obs["pixels"]["front"])
        assert frame["observation.state"].shape == (16,)  # the joint layout is untouched
        firsts.append(image)
    assert not np.array_equal(firsts[0], firsts[1]) and not np.array_equal(firsts[1], firsts[2])
    env.close()
