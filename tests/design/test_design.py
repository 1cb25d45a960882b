"""Design optimisation (issue 11): the search, a written design everywhere, re-targeted datasets."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from dexhand.design.objectives import segment_distance, synthetic_motions
from dexhand.design.optimize import search
from dexhand.design.space import (
    ZERO_FIELDS,
    ZERO_RANGE_DEG,
    DesignSpace,
    read_variables,
    write_design,
)
from dexhand.robots.model.hand_config import load_hand_config
from dexhand.robots.model.kinematics import ChainKinematics

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# A palm layout well away from the default (mm, deg), inside the stated bounds.
LAYOUT = {
    "thumb_x": 30.0,
    "thumb_y": 8.0,
    "thumb_z": 45.0,
    "thumb_rx": 5.0,
    "thumb_ry": -30.0,
    "thumb_rz": -30.0,
    "finger_spacing": 34.0,
    "finger_splay": 5.0,
    "finger_drop": 5.0,
}
# The bounds the issue asks the module to state, written here independently.
BOUNDS = {
    "thumb_x": (18, 45),
    "thumb_y": (-5, 45),
    "thumb_z": (5, 70),
    "thumb_rx": (-45, 45),
    "thumb_ry": (-45, 45),
    "thumb_rz": (-45, 45),
    "finger_spacing": (26, 55),
    "finger_splay": (-5, 20),
    "finger_drop": (-5, 20),
}


@pytest.fixture(scope="module")
def design_file(tmp_path_factory) -> Path:
    space = DesignSpace()
    x = np.array([LAYOUT[n] for n in space.names])
    return write_design(space.raw(x), tmp_path_factory.mktemp("design") / "design.yaml", "test")


@pytest.fixture(scope="module")
def tiny_motions():
    """One synthetic hand, each gesture held 0.2 s: about 40 frames, a fraction of a second."""
    return synthetic_motions((1.0,), seed=0, hold_s=0.2, transition_s=0.2)


def test_search_improves_on_the_default_and_never_leaves_its_bounds(tiny_motions):
    result = search(
        tiny_motions,
        seed=0,
        minutes=5.0,
        max_evals=14,
        workspace_samples=2000,
        progress=False,
        link_lengths=True,
        joint_zeros=True,
    )
    assert result.evaluations == 14 and result.stopped == "budget (evaluations)"
    assert result.best.score["total"] < result.default.score["total"] - 0.5
    assert result.history[0] == result.default.score["total"]
    default_links = {k: v for k, v in read_variables(load_hand_config()).items() if "row" in k}
    for x in result.designs:
        values = read_variables(result.space.config(x))  # what the written YAML holds
        for name, (lo, hi) in BOUNDS.items():
            assert lo - 1e-9 <= values[name] <= hi + 1e-9, (name, values[name])
        for name, ref in default_links.items():
            assert abs(values[name] / ref - 1.0) <= 0.15 + 1e-3, (name, values[name])
        for name in ZERO_FIELDS:  # a mounting angle, within +-30 degrees; the limits stay
            assert abs(values[name]) <= ZERO_RANGE_DEG + 1e-9, (name, values[name])
        np.testing.assert_allclose([values[n] for n in result.space.names], x, atol=1e-9)


def test_a_search_can_start_from_an_earlier_design(tiny_motions):
    space = DesignSpace(joint_zeros=True)
    x = space.default_vector()
    x[space.names.index("thumb_ip_zero")] = -12.5
    x[space.names.index("thumb_x")] = 30.0
    result = search(
        tiny_motions, seed=3, max_evals=4, workspace_samples=2000, progress=False,
        joint_zeros=True, start_from=space.config(x),
    )  # fmt: skip
    assert any(np.array_equal(d, x) for d in result.designs), "the start was not evaluated"
    assert result.best.score["total"] <= min(result.history) + 1e-12


def test_a_joint_zero_turns_the_link_not_the_servo_range():
    """thumb_ip_zero = -20: the same fingertip at q_ip 20 degrees higher; limits unchanged."""
    space = DesignSpace(joint_zeros=True)
    x = space.default_vector()
    x[space.names.index("thumb_ip_zero")] = -20.0
    design, default = space.config(x), load_hand_config()
    np.testing.assert_array_equal(design.lower, default.lower)
    np.testing.assert_array_equal(design.upper, default.upper)
    q = np.radians([30.0, 20.0, 40.0, -25.0])  # a hyperextended ip, beyond the -10 limit
    shifted = q + np.radians([0.0, 0.0, 0.0, 20.0])
    tip = ChainKinematics(default.chain("thumb")).tip(q)
    np.testing.assert_allclose(ChainKinematics(design.chain("thumb")).tip(shifted), tip, atol=1e-12)
    assert read_variables(design)["thumb_ip_zero"] == -20.0


def test_the_default_vector_is_the_packaged_hand():
    space = DesignSpace(link_lengths=True, joint_zeros=True)
    hand, default = space.config(space.default_vector()), load_hand_config()
    for a, b in zip(hand.chains, default.chains, strict=True):
        np.testing.assert_array_equal(a.base, b.base)
        assert a.dh == b.dh and a.servo_ids == b.servo_ids and a.joint_names == b.joint_names


def test_written_design_keeps_names_ids_and_limits_and_moves_the_palm(design_file):
    design, default = load_hand_config(design_file), load_hand_config()
    assert design.joint_names == default.joint_names and design.servo_ids == default.servo_ids
    np.testing.assert_array_equal(design.lower, default.lower)
    np.testing.assert_array_equal(design.upper, default.upper)
    raw = yaml.safe_load(design_file.read_text())
    thumb = next(c for c in raw["chains"] if c["name"] == "thumb")
    assert thumb["base"]["origin"] == [30.0, 8.0, 45.0]
    index = next(c for c in raw["chains"] if c["name"] == "index")["base"]
    assert index["origin"] == [0.0, 34.0, 90.0]  # 95 - drop 5
    assert index["z"][1] == pytest.approx(np.sin(np.radians(5.0)))  # fanned toward the thumb
    assert {k: read_variables(design)[k] for k in LAYOUT} == pytest.approx(LAYOUT)


def test_written_design_loads_in_model_export_analysis_and_retargeter(design_file, tmp_path):
    import mujoco

    from dexhand.lerobot_ext.cli import main
    from dexhand.people.synthetic_hand import SyntheticHand

    mjcf = tmp_path / "hand.xml"
    assert (
        main(
            [
                "model",
                "export",
                "--format",
                "mjcf",
                "--config",
                str(design_file),
                "--out",
                str(mjcf),
            ]
        )
        == 0
    )
    model = mujoco.MjModel.from_xml_path(str(mjcf))
    names = [model.joint(i).name for i in range(model.njnt)]
    assert names == load_hand_config().joint_names
    np.testing.assert_allclose(model.body("thumb_base").pos, [0.030, 0.008, 0.045])
    assert (
        main(
            [
                "analyze",
                "workspace",
                "--config",
                str(design_file),
                "--samples",
                "2000",
                "--alpha-points",
                "1000",
                "--no-plots",
                "--out",
                str(tmp_path / "ws"),
            ]
        )
        == 0
    )
    ws = json.loads((tmp_path / "ws" / "workspace.json").read_text())
    assert ws["chains"]["finger"]["link_sum_mm"] == pytest.approx(202.13)
    kp = SyntheticHand(seed=1).sequence(["open", "pinch_index"], hold_s=0.3).keypoints
    np.save(tmp_path / "kp.npy", kp)
    out = tmp_path / "q.npy"
    assert (
        main(
            [
                "retarget",
                "--input",
                str(tmp_path / "kp.npy"),
                "--output",
                str(out),
                "--hand-config",
                str(design_file),
            ]
        )
        == 0
    )
    q = np.load(out)
    design = load_hand_config(design_file)
    assert q.shape == (len(kp), 16)
    assert np.all(q >= np.degrees(design.lower) - 1e-9) and np.all(q <= np.degrees(design.upper))


def test_written_design_runs_in_the_sim_and_the_env(design_file):
    from dexhand.envs.hand_env import DexHandEnv
    from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig

    robot = DexHandSim(DexHandSimConfig(hand_config=design_file))
    robot.connect()
    try:
        thumb_base = robot.sim.model.body("thumb_base")
        np.testing.assert_allclose(thumb_base.pos, [0.030, 0.008, 0.045])
        sent = robot.send_action({f"{n}.pos": 10.0 for n in robot.hand.joint_names})
        assert len(sent) == 16
    finally:
        robot.disconnect()
    env = DexHandEnv(task="pinch_index", hand_config=design_file, render_mode=None)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.zeros(env.action_space.shape, np.float32))
    assert env.unwrapped.hand.chain("thumb").base[0, 3] == pytest.approx(0.030)
    env.close()


def test_segment_distance_against_closed_forms():
    p0, p1 = np.array([0.0, 0, 0]), np.array([1.0, 0, 0])
    assert segment_distance(p0, p1, np.array([0.5, 1, -1.0]), np.array([0.5, 1, 1.0])) == 1.0
    assert segment_distance(p0, p1, np.array([2.0, 0, 0]), np.array([3.0, 0, 0])) == 1.0  # ends
    parallel = segment_distance(p0, p1, np.array([0.2, 0.3, 0]), np.array([0.8, 0.3, 0]))
    assert parallel == pytest.approx(0.3)
    skew = segment_distance(p0, p1, np.array([1.5, -1, 0.4]), np.array([1.5, 1, 0.4]))
    assert skew == pytest.approx(np.hypot(0.5, 0.4))


def test_design_report_of_the_default_against_itself_is_unchanged(tmp_path, monkeypatch):
    from dexhand.design import report
    from dexhand.design.report import write_report
    from dexhand.robots.model.hand_config import default_config_path

    monkeypatch.setattr(report, "EVAL_SCALES", (1.0,))  # one synthetic hand: seconds

    data = write_report(default_config_path(), tmp_path, None, None, 2000, plots=False)
    md = (tmp_path / "design.md").read_text()
    assert json.loads((tmp_path / "design.json").read_text())["table"] == [
        list(r) for r in data["table"]
    ]
    rows = [r for r in data["table"] if "tip error" in r[0] or "limit" in r[0]]
    assert len(rows) == 4 + 1 + 4 + 1 and all(a == b for _, a, b, _ in rows)
    assert "| thumb tip error, synthetic hands (mm) |" in md
    assert data["goals_met"]["saturation_le_10pct"] is False  # today's thumb saturates


def _dataset_with_keypoints(root: Path) -> None:
    """A 2-episode toy dataset of the default hand and its human keypoints beside it."""
    from toy_dataset import make_toy_dataset

    from dexhand.people.synthetic_hand import SyntheticHand

    make_toy_dataset(root, episodes_per_task=1, n_frames=30, tasks=("pinch_index", "pinch_ring"))
    side = root / "human_keypoints"
    side.mkdir()
    for i, task in enumerate(("pinch_index", "pinch_ring")):
        seq = SyntheticHand(seed=i).sequence(["open", task], hold_s=0.5, transition_s=0.3)
        np.save(side / f"episode_{i:06d}.npy", seq.keypoints[:30])


def _cli(*args) -> int:
    from dexhand.lerobot_ext.cli import main

    return main([str(a) for a in args])


def test_retargeted_dataset_replays_on_the_sim_with_the_design(design_file, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from dexhand.lerobot_ext.commands.replay import replay
    from dexhand.robots.model.kinematics import HandKinematics
    from dexhand.teleop.retarget.config import RetargetConfig, load_retarget_config
    from dexhand.teleop.retarget.retargeter import Retargeter

    src, dst = tmp_path / "human", tmp_path / "for_design"
    _dataset_with_keypoints(src)
    uncapped = load_retarget_config().to_dict() | {"max_time_ms": 1e4}  # no load dependence
    (tmp_path / "rt.yaml").write_text(yaml.safe_dump(uncapped))
    args = ["retarget-dataset", "--dataset", src, "--hand-config", design_file]
    out = ["--output-dataset", dst, "--retarget-config", tmp_path / "rt.yaml"]
    assert _cli(*args, *out) == 0
    ds = LeRobotDataset("local/for_design", root=dst)
    assert ds.meta.total_episodes == 2 and ds.num_frames == 60
    assert ds.meta.episodes["tasks"][0] == ["pinch_index"]
    action = np.stack([np.asarray(a) for a in ds.hf_dataset["action"]])
    episode = np.asarray(ds.hf_dataset["episode_index"])
    design = load_hand_config(design_file)
    gaps = HandKinematics(design).thumb_gaps(np.radians(action))
    assert gaps["index"][episode == 0][-1] < 0.015  # the design's thumb meets the index
    # The actions are the design's retargeting of the stored human keypoints.
    rt = Retargeter(RetargetConfig.from_dict(uncapped), design)
    kp = np.load(src / "human_keypoints" / "episode_000001.npy")
    rt.calibrate(kp)
    np.testing.assert_allclose(action[episode == 1], [rt.retarget_deg(k) for k in kp], atol=1e-3)
    report = replay(
        dst,
        episode=0,
        report=tmp_path / "replay.json",
        extra=[f"--robot.hand_config={design_file}"],
    )
    assert report["command_error"]["frames"] >= 29
    assert report["state_error"]["mean_deg"] < 1.0  # the replay is the recorded episode again
    assert _cli(*args, *out) == 2  # the output exists: refused


def test_retarget_dataset_names_missing_keypoints(design_file, tmp_path, capsys):
    from toy_dataset import make_toy_dataset

    make_toy_dataset(tmp_path / "bare", episodes_per_task=1, n_frames=5, tasks=("pinch_index",))
    args = ["--dataset", tmp_path / "bare", "--hand-config", design_file]
    assert _cli("retarget-dataset", *args, "--output-dataset", tmp_path / "out") == 2
    assert "episode 0 has no human keypoints" in capsys.readouterr().err


def test_the_shipped_optimized_design_runs_the_sim_env_and_keeps_the_interface():
    """configs/hand/optimized.yaml (issue 11's best design): the default's joints, IDs and
    limits; the env steps it; its MJCF compiles with the thumb base where the YAML puts it."""
    import mujoco

    from dexhand.envs.hand_env import DexHandEnv
    from dexhand.robots.model.export import build_mjcf

    path = Path(__file__).resolve().parents[2] / "dexhand" / "configs" / "hand" / "optimized.yaml"
    design, default = load_hand_config(path), load_hand_config()
    assert design.joint_names == default.joint_names and design.servo_ids == default.servo_ids
    np.testing.assert_array_equal(design.lower, default.lower)
    np.testing.assert_array_equal(design.upper, default.upper)
    assert read_variables(design)["thumb_ip_zero"] != 0.0  # it is not the default
    env = DexHandEnv("pinch_index", hand_config=path)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.full(16, 10.0))
    assert info["task"] == "pinch_index"
    model = mujoco.MjModel.from_xml_string(build_mjcf(design))
    np.testing.assert_allclose(model.body("thumb_base").pos, design.chain("thumb").base[:3, 3])
