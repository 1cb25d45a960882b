"""The scene operator (``--teleop.source=operator``): a synthetic person who reads the object scene
drives ``dexhand_gesture`` under a native lerobot-record, so the recorded path is human
keypoints -> filter -> retargeting -> robot; its hand reaches the expert's plan when retargeted."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from pipeline_fixtures import record_args, require_lerobot_datasets, run_native, virtual_clock

require_lerobot_datasets()

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

FPS = 30  # the plan's own tick rate: one recorded frame is one control tick
EPISODE_S = 1.2  # 36 ticks: the expert's grasp is closed by tick 30
SEED = 3
TRIES = 2  # plans the operator rehearses per episode (default 10): a short test
KEY = "teleop.human_keypoints"
FINGERS = ("index", "middle", "ring")


def _column(ds: LeRobotDataset, key: str) -> np.ndarray:
    return np.stack([np.asarray(x) for x in ds.hf_dataset[key]])


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    """Two grasp_hold episodes by native lerobot-record, dexhand_gesture on the operator."""
    root = tmp_path_factory.mktemp("op") / "operator_rec"
    extra = {
        "teleop.source": f"operator:{SEED}",
        "robot.task": "grasp_hold",
        "robot.camera": "front",
        "dataset.fps": FPS,
        "teleop.retarget_options": "{max_time_ms: 10000}",  # no wall-clock cut-off: exact data
        "teleop.source_options": f"{{tries: {TRIES}}}",
    }
    with virtual_clock(FPS):
        run_native("record", record_args(root, "grasp_hold", 2, EPISODE_S, **extra))
    return root


@pytest.fixture(scope="module")
def dataset(recording) -> LeRobotDataset:
    return LeRobotDataset(f"local/{recording.name}", root=recording)


@pytest.fixture(scope="module")
def reference() -> dict[str, list[np.ndarray]]:
    """Two episodes without lerobot-record: the teleoperator on the operator, on a robot of its
    own (same task and seeds), driven as lerobot-record drives it; per episode its keypoints,
    its actions and what the operator rehearsed for them."""
    from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig
    from dexhand.teleop.gesture_teleop import DexHandGesture, DexHandGestureConfig

    robot = DexHandSim(DexHandSimConfig(task="grasp_hold"))
    robot.connect()
    config = DexHandGestureConfig(
        source=f"operator:{SEED}",
        retarget_options={"max_time_ms": 1e4},
        source_options={"tries": TRIES},
    )
    teleop = DexHandGesture(config)
    teleop.connect()
    out: dict[str, list[np.ndarray]] = {"keypoints": [], "actions": [], "rehearsed": []}
    frames = math.ceil(EPISODE_S * FPS)
    for ep in range(2):
        if ep:
            robot.start_episode()
        teleop.bind_robot(robot)
        kp, actions = [], []
        for _ in range(frames):
            action = teleop.get_action()
            actions.append(list(action.values()))
            robot.send_action(action)
            kp.append(teleop.recorded_frame()[KEY])
        out["keypoints"].append(np.array(kp))
        out["actions"].append(np.array(actions))
        source = teleop.source
        out["rehearsed"].append(source.live_actions(source.current)[:frames])
    robot.disconnect()
    return out


def test_record_has_images_joint_layout_and_finite_human_keypoints(dataset, hand_config):
    names = [f"{n}.pos" for n in hand_config.joint_names]
    for key in ("observation.state", "action"):
        assert dataset.features[key]["shape"] == (16,) and dataset.features[key]["names"] == names
    assert dataset.features["observation.images.front"]["shape"][:2] == (96, 128)
    assert tuple(dataset[0]["observation.images.front"].shape) == (3, 96, 128)
    frames = math.ceil(EPISODE_S * FPS)
    assert list(dataset.meta.episodes["length"]) == [frames, frames]  # exact: virtual clock
    kp = _column(dataset, KEY)
    assert kp.shape == (2 * frames, 21, 3) and np.isfinite(kp).all()  # dropout 0: all detected


def test_human_keypoints_are_a_new_person_per_episode_and_reproducible(dataset, reference):
    from dexhand.teleop.pinch import hand_size

    kp, episode = _column(dataset, KEY), _column(dataset, "episode_index")
    frames = math.ceil(EPISODE_S * FPS)
    sizes = [np.median([hand_size(k) for k in kp[episode == ep]]) for ep in (0, 1)]
    assert abs(sizes[0] - sizes[1]) > 0.002  # another hand (sizes drawn N(1, 0.07) x 18.5 cm)
    assert 0.14 < min(sizes) and max(sizes) < 0.23
    assert len(kp) == 2 * frames
    for ep in (0, 1):
        np.testing.assert_allclose(kp[episode == ep], reference["keypoints"][ep], rtol=0, atol=1e-6)


def test_the_operator_rehearses_exactly_what_the_teleoperator_sends(reference):
    """The plan the operator keeps was judged on the actions the teleoperator then sends (its
    filter and retargeter on the episode's tracker noise), not on a noise-free idealisation."""
    for ep in (0, 1):
        np.testing.assert_allclose(reference["actions"][ep], reference["rehearsed"][ep], rtol=0,
                                   atol=1e-6)  # fmt: skip


def _offline_actions(kp: np.ndarray) -> np.ndarray:
    """The stored keypoints retargeted offline: the teleop's default filter and retargeter,
    from rest, one frame after the other (degrees)."""
    from dexhand.teleop.filters import make_filter
    from dexhand.teleop.gesture_teleop import DexHandGestureConfig
    from dexhand.teleop.palm_frame import to_palm
    from dexhand.teleop.retarget.config import load_retarget_config
    from dexhand.teleop.retarget.retargeter import Retargeter

    cfg = dataclasses.replace(load_retarget_config(), max_time_ms=1e4)  # as recorded
    filt, retargeter = make_filter(DexHandGestureConfig().filter), Retargeter(cfg)
    return np.array(
        [np.degrees(retargeter.retarget(filt(to_palm(k), i / FPS), "right")) for i, k in
         enumerate(kp.astype(float))]
    )  # fmt: skip


def _curl(actions: np.ndarray, joints: list[int]) -> float:
    """How much the flexion joints closed from the first frame to the last (degrees)."""
    return float(actions[-1, joints].sum() - actions[0, joints].sum())


def test_offline_retargeting_of_the_keypoints_closes_the_fingers_the_actions_close(dataset):
    kp, episode = _column(dataset, KEY), _column(dataset, "episode_index")
    action = _column(dataset, "action")
    closed_any = False
    for ep in (0, 1):
        offline, recorded = _offline_actions(kp[episode == ep]), action[episode == ep]
        # the same pipeline; the keypoints are stored as float32, and the solver's stopping
        # tests turn that into up to 0.22 degrees on a deep curl, where the grasp-depth map's
        # targets leave a flat valley (0.05 before the map)
        np.testing.assert_allclose(offline, recorded, rtol=0, atol=0.3)
        for i in range(len(FINGERS)):
            flexion = [4 * i, 4 * i + 2, 4 * i + 3]  # mcp_flex, pip, dip
            if _curl(recorded, flexion) > 30.0:  # a finger the demonstration closes ...
                closed_any = True
                assert _curl(offline, flexion) > 0.8 * _curl(recorded, flexion)  # ... offline too
        change = offline[-1] - offline[0], recorded[-1] - recorded[0]
        cosine = change[0] @ change[1] / (np.linalg.norm(change[0]) * np.linalg.norm(change[1]))
        assert cosine > 0.95
    assert closed_any


def test_operator_refuses_a_robot_without_an_object_scene():
    from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig
    from dexhand.teleop.gesture_teleop import DexHandGesture, DexHandGestureConfig
    from dexhand.teleop.sources import make_source

    teleop = DexHandGesture(DexHandGestureConfig(source="operator"))
    teleop.connect()
    with pytest.raises(RuntimeError, match="bind_robot"):
        teleop.get_action()  # nothing bound: no scene to look at
    with pytest.raises(ValueError, match="--robot.task=grasp_hold"):
        teleop.bind_robot(DexHandSim(DexHandSimConfig()))
    with pytest.raises(ValueError, match="dexhand_sim"):
        teleop.bind_robot(object())
    with pytest.raises(ValueError, match="not an integer"):
        make_source("operator:x")
    # another source ignores the robot
    other = DexHandGesture(DexHandGestureConfig(source="synthetic"))
    other.connect()
    other.bind_robot(DexHandSim(DexHandSimConfig()))
    assert np.isfinite(list(other.get_action().values())).all()


# Stated tolerance (measured): the operator's hand, retargeted frame after frame by an
# independent retargeter (noise-free), ends with every robot fingertip (on pinches, the two
# pinching ones) within TIP_TOL_MM of where the expert's plan puts it. Grasps: 40 mm (a human
# finger inside its range of motion cannot curl as deep as the robot's: 0-38 mm on these
# seeds, 0-26 mm before the operator kept to that range). Pinches, by the pinching finger:
# 10 mm on the ring (6.6 and 7.9 mm: since the pinch anchors the robot's ring pinch, its ring
# abducted about 70 deg, is reached; before, it was out of reach and only the gap was
# checked), 35 mm on the index (17-29 mm: the expert's side-on index pinch, its index abducted
# 35-55 deg away from the thumb, is followed worst since the anchors; 0-7.8 mm before, when no
# index episode held either). A pinch's thumb-to-fingertip gap is within GAP_TOL_MM of the
# plan's less the operator's squeeze (the cube is 10-25 mm). The correction never does worse
# than the inverse fit alone (links 48 / 25 / 51 mm against 79 / 25 / 51).
TIP_TOL_MM = {"grasp_hold": 40.0, "ring": 10.0, "middle": 10.0, "index": 35.0}
GAP_TOL_MM = 1.0


def _config(postures: bool = True):
    """The packaged retarget settings, with or without the pinch postures."""
    from dexhand.teleop.retarget.config import load_retarget_config

    cfg = load_retarget_config()
    if not postures:
        cfg.pinch_postures = None
    return cfg


def _operator_hand(task: str, seed: int, steps: int, hand_config, postures: bool = True):
    """(the operator's solver, its hand following the expert's plan, the plan, the object)."""
    from dexhand.envs.object_experts import ObjectExpert
    from dexhand.people.operator_hand import OperatorHand, plan_keyframes
    from dexhand.people.synthetic_hand import HandShape
    from dexhand.robots.sim.objects import sample_object

    obj = sample_object("grasp" if task == "grasp_hold" else "pinch", seed)
    plan = ObjectExpert(task, hand_config).plan(np.zeros(16), obj)
    shape = HandShape.sample(np.random.default_rng(seed))
    solver = OperatorHand(shape, _config(postures), hand_config, steps=steps)
    return solver, solver.follow(plan, plan_keyframes(plan), 10), plan, obj


def _retargeted_end(task: str, seed: int, steps: int, hand_config, postures: bool = True):
    """(robot points at the end of the operator's retargeted hand, at the plan's end, object)."""
    from dexhand.people.operator_hand import deadline_free
    from dexhand.teleop.retarget.retargeter import Retargeter

    solver, hand, plan, obj = _operator_hand(task, seed, steps, hand_config, postures)
    # told nothing but the keypoints; no time limit per frame (a loaded machine cuts it short)
    retargeter = Retargeter(deadline_free(_config(postures)), hand_config)
    q = [retargeter.retarget(solver.keypoints(a), "right") for a in hand.frames][-1]
    return retargeter.robot_points(q), retargeter.robot_points(np.radians(plan[-1])), obj


def _links_error(got: dict, want: dict) -> float:
    return max(float(np.linalg.norm(got[c][1:] - want[c][1:], axis=-1).max()) for c in got)


@pytest.mark.parametrize(("task", "seed"), [("grasp_hold", 1), ("grasp_hold", 2),
                                            ("grasp_hold", 4), ("pinch_object", 0),
                                            ("pinch_object", 1), ("pinch_object", 5)])  # fmt: skip
def test_operator_hand_retargeted_reaches_the_experts_plan(task, seed, hand_config):
    """The fit of an expert's plan (the operator's later tries). A pinch's through the anchors
    alone: with the postures a held pinch takes the robot's own (the aimed pinch, below)."""
    got, want, obj = _retargeted_end(task, seed, 4, hand_config, task == "grasp_hold")
    if task == "pinch_object":  # the person squeezes the cube SQUEEZE_MM more than the plan
        from dexhand.people.operator_hand import SQUEEZE_MM

        gap = [np.linalg.norm(p[obj.finger][4] - p["thumb"][4]) for p in (got, want)]
        assert abs(gap[0] - (gap[1] - SQUEEZE_MM)) < GAP_TOL_MM
    tol = TIP_TOL_MM[task if task == "grasp_hold" else obj.finger]
    chains = ("index", "middle", "ring", "thumb") if task == "grasp_hold" else (obj.finger, "thumb")
    for chain in chains:
        assert np.linalg.norm(got[chain][4] - want[chain][4]) < tol, chain
    if task == "grasp_hold":
        plain, _, _ = _retargeted_end(task, seed, 0, hand_config)
        assert _links_error(got, want) <= _links_error(plain, want) + 0.1


def test_the_held_pose_is_judged_at_the_end_of_the_hold_too(hand_config):
    """A robot that lets go late in the hold (here: the open hand over the last ticks, as a
    retargeter leaving the held pose for another branch would) shows in the score of a hand
    watched to the end (the operator's second try of each plan): its last keyframe is judged
    at the plan's end, not once settled."""
    from dexhand.envs.object_experts import ObjectExpert
    from dexhand.people.operator_hand import OperatorHand, plan_keyframes
    from dexhand.people.synthetic_hand import HandShape
    from dexhand.robots.sim.objects import sample_object

    plan = ObjectExpert("grasp_hold", hand_config).plan(np.zeros(16), sample_object("grasp", 1))
    solver = OperatorHand(HandShape.sample(np.random.default_rng(1)), _config(), hand_config, 1)
    keys = plan_keyframes(plan)
    assert keys[-1] + 10 < len(plan) - 20  # the settled look comes before the letting go

    def lets_go_late(frames):
        robot = solver.simulate(frames, plan[0])
        robot[-20:] = 0.0
        return robot

    hand = solver.follow(plan, keys, 10, lets_go_late, to_the_end=True)
    assert hand.errors_mm[-1] >= solver.points_error(np.zeros(16), plan[-1]) - 1e-6 > 20.0


@pytest.mark.parametrize("scene", [0, 1])  # a ring and an index pinch
def test_the_aimed_pinch_opens_the_grip_before_closing_it(scene):
    """The operator's first try at a pinch reaches as people do: through the same pinch with
    its tips PRESHAPE_GAP full-pinch distances apart (the index's wider than at rest), then
    closed inside the pinch's distance gate."""
    from dexhand.people.operator_hand import OperatorHand, plan_keyframes
    from dexhand.people.scene_operator import PRESHAPE_AT, PRESHAPE_GAP, SceneOperator
    from dexhand.people.synthetic_hand import hand_points
    from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig
    from dexhand.teleop.keypoints import TIPS
    from dexhand.teleop.pinch import hand_size

    robot = DexHandSim(DexHandSimConfig(task="pinch_object", scene_seed=scene))
    robot.connect()
    operator = SceneOperator(seed=0, tries=1)  # the first try only: the aimed pinch
    operator.bind_robot(robot)
    ep, finger = operator.current, robot.scene_object.finger
    relaxed = OperatorHand(ep.shape, operator.retarget, operator.hand_config).relaxed()
    size = operator.retarget.pinch_thresholds.close * hand_size(hand_points(ep.shape, relaxed))

    def gap(t: int) -> float:  # in full-pinch distances
        kp = hand_points(ep.shape, ep.hand.frames[t])
        return float(np.linalg.norm(kp[TIPS[finger]] - kp[TIPS["thumb"]])) / size

    last = plan_keyframes(ep.plan_deg)[-1]
    assert abs(gap(int(PRESHAPE_AT * last)) - PRESHAPE_GAP) < 0.1
    assert gap(last) < 1.0 and gap(len(ep.hand.frames) - 1) < 1.0
    robot.disconnect()


@pytest.mark.parametrize("seed", [0, 1, 5, 9])
def test_an_aimed_pinch_retargets_to_the_robots_pinch_at_the_cube(seed, hand_config):
    """The operator's first try at a pinch (OperatorHand.aim_pinch): a person's full pinch,
    held where the retargeter's pinch posture lands on the cube, in a person's range of
    motion. Retargeted from the open hand (told nothing but the keypoints), the robot's pinch
    is the table's posture at the offset the person's pinch gives (within 1 degree on every
    joint of the finger and the thumb), and that offset is within 5 mm of the cube's (0.1-4.7
    measured: the ring's aim of seed 0 is at the end of that person's reach)."""
    from dexhand.people.hand_model import outside_rom
    from dexhand.people.operator_hand import OperatorHand, deadline_free
    from dexhand.people.synthetic_hand import HandShape
    from dexhand.robots.sim.objects import sample_object
    from dexhand.teleop.keypoints import TIPS
    from dexhand.teleop.palm_frame import to_palm
    from dexhand.teleop.retarget.retargeter import Retargeter
    from dexhand.teleop.retarget.terms import MM

    obj, f = sample_object("pinch", seed), sample_object("pinch", seed).finger
    solver = OperatorHand(HandShape.sample(np.random.default_rng(seed)), _config(), hand_config)
    r = solver.retargeter
    offset = 1000.0 * np.asarray(obj.pos) - np.asarray(r.anchors[f][0])
    angles = solver.aim_pinch(f, offset, solver.relaxed())
    assert not outside_rom(angles)
    rt = Retargeter(deadline_free(solver._settings), hand_config)
    kp = solver.keypoints(angles)
    for _ in range(12):
        q = np.degrees(rt.retarget(kp, "right"))
    assert rt.info.activations[f] >= 0.5
    palm = to_palm(kp, "right", rt.alpha() * MM)
    mid = 0.5 * (palm[TIPS[f]] + palm[TIPS["thumb"]])
    aimed = rt.postures.gain * (mid - np.asarray(rt.postures.usual[f]))
    assert np.linalg.norm(aimed - offset) < 5.0, (f, aimed, offset)
    got = np.r_[q[rt.slices[f]], q[rt.slices["thumb"]]]
    want = rt.postures.pose_deg(f, aimed.tolist())
    assert np.abs(got - want).max() < 1.0, (f, got - want)


@pytest.mark.parametrize(("task", "seed"), [("grasp_hold", 1), ("pinch_object", 0),
                                            ("pinch_object", 5)])  # fmt: skip
def test_every_pose_the_operator_forms_is_inside_a_persons_range_of_motion(task, seed, hand_config):
    """A plausible person: every frame of the operator's hand keeps the published active range
    of motion (hand_model.FINGER_ROM_DEG, THUMB_ROM_DEG), the pinky included."""
    from dexhand.people.hand_model import outside_rom

    _, hand, _, _ = _operator_hand(task, seed, 4, hand_config)
    assert hand.frames
    bad = {t: outside_rom(a) for t, a in enumerate(hand.frames) if outside_rom(a)}
    assert bad == {}


def test_the_range_of_motion_check_names_the_joint():
    from dexhand.people.hand_model import HandAngles, outside_rom

    fingers = {f: np.radians([10.0, 0.0, 10.0, 5.0]) for f in ("index", "middle", "ring", "pinky")}
    thumb = np.radians([0.0, 0.0, 5.0, 5.0])
    assert outside_rom(HandAngles(fingers, thumb)) == []
    fingers["ring"] = np.radians([10.0, 30.0, 115.0, 5.0])  # abducted 30, PIP past 100
    thumb = np.radians([0.0, 0.0, 70.0, 5.0])  # thumb MCP past 55
    assert outside_rom(HandAngles(fingers, thumb)) == ["ring.mcp_abd", "ring.pip", "thumb.mcp"]


def test_operator_source_takes_its_seed_and_the_teleoperators_settings():
    from dexhand.teleop.gesture_teleop import DexHandGesture, DexHandGestureConfig
    from dexhand.teleop.sources import make_source

    assert make_source("operator:7").seed == 7
    teleop = DexHandGesture(DexHandGestureConfig(source="operator", seed=4, filter="none",
                                                 alpha=1.3))  # fmt: skip
    teleop.connect()
    source = teleop.source
    assert (source.seed, source.filter, source.retarget.alpha) == (4, "none", 1.3)
    assert source.hand_config is teleop.hand_config
