"""Recordings keep the human hand and the expert records: lerobot-record with dexhand_gesture
stores ``teleop.human_keypoints`` frame by frame (LeRobot's tools still work on the dataset),
and ``--teleop.type=dexhand_expert`` records the env's expert on dexhand_sim with a camera."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pipeline_fixtures import (
    record_args,
    replay_on_sim,
    require_lerobot_datasets,
    run_native,
    virtual_clock,
)

require_lerobot_datasets()

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402
from lerobot.utils.feature_utils import dataset_to_policy_features  # noqa: E402

FPS = 10  # low: few frames, exact on the virtual clock
EPISODE_S = 1.0
SEED, DROPOUT = 5, 0.3  # the synthetic human, losing about 30 % of the frames
KEY = "teleop.human_keypoints"


def _load(root: Path) -> LeRobotDataset:
    return LeRobotDataset(f"local/{root.name}", root=root)


def _column(ds: LeRobotDataset, key: str) -> np.ndarray:
    return np.stack([np.asarray(x) for x in ds.hf_dataset[key]])


@pytest.fixture(scope="module")
def gesture(tmp_path_factory) -> Path:
    """Two 1 s episodes at 10 fps, native lerobot-record, dexhand_gesture on a synthetic hand."""
    root = tmp_path_factory.mktemp("kp") / "gesture_kp"
    extra = {"dataset.fps": FPS, "teleop.source": f"synthetic:{SEED}", "teleop.dropout": DROPOUT}
    with virtual_clock(FPS):
        run_native("record", record_args(root, "pinch_index", 2, EPISODE_S, **extra))
    return root


def _reference_keypoints(n: int) -> np.ndarray:
    """The synthetic source's first n frames read directly: keypoints, NaN where lost."""
    from dexhand.teleop.sources import make_source

    source = make_source(f"synthetic:{SEED}", dropout=DROPOUT, realtime=False)
    source.connect()
    out = np.full((n, 21, 3), np.nan, np.float32)
    for i in range(n):
        pose = source.read()
        if pose.detected:
            out[i] = pose.keypoints
    source.close()
    return out


def test_gesture_recording_keeps_the_human_keypoints_frame_by_frame(gesture, hand_config):
    ds = _load(gesture)
    names = [f"{n}.pos" for n in hand_config.joint_names]
    for key in ("observation.state", "action"):  # the 16-joint layout is untouched
        assert ds.features[key]["shape"] == (16,) and ds.features[key]["names"] == names
    assert ds.features[KEY]["dtype"] == "float32" and tuple(ds.features[KEY]["shape"]) == (21, 3)
    frames = math.ceil(EPISODE_S * FPS)
    assert list(ds.meta.episodes["length"]) == [frames, frames]
    kp = _column(ds, KEY)
    expected = _reference_keypoints(2 * frames)  # reset_time_s=0: no frame read between episodes
    lost = np.isnan(expected).all(axis=(1, 2))
    assert 2 <= lost.sum() <= 2 * frames - 5  # both kinds of frame are in the recording
    np.testing.assert_array_equal(np.isnan(kp), np.isnan(expected))
    np.testing.assert_allclose(kp[~lost], expected[~lost], rtol=0, atol=1e-6)
    assert tuple(ds[3][KEY].shape) == (21, 3)  # LeRobotDataset.__getitem__ serves it
    # policies never see it: not an observation.* feature
    assert KEY not in dataset_to_policy_features(ds.features)


def test_keypoint_stats_are_finite_and_count_only_the_measured_frames(gesture):
    text = (gesture / "meta" / "stats.json").read_text()
    stats = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in stats.json"))[KEY]
    kp = _column(_load(gesture), KEY)
    seen = kp[~np.isnan(kp).all(axis=(1, 2))]
    assert stats["count"] == [len(seen)]
    np.testing.assert_allclose(stats["mean"], seen.mean(axis=(0, 1)), rtol=0, atol=1e-5)


def test_lerobot_train_dexbc_trains_on_a_keypoint_recording(gesture, tmp_path):
    out = tmp_path / "run"
    run_native(
        "train",
        [
            "--policy.type=dexbc",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--policy.hidden_dim=32",
            f"--dataset.repo_id=local/{gesture.name}",
            f"--dataset.root={gesture}",
            f"--output_dir={out}",
            "--steps=3",
            "--batch_size=8",
            "--save_freq=3",
            "--num_workers=0",
            "--env_eval_freq=0",
            "--wandb.enable=false",
        ],
    )
    config = json.loads((out / "checkpoints/last/pretrained_model/config.json").read_text())
    assert KEY not in config["input_features"]
    assert "observation.state" in config["input_features"]


def test_lerobot_replay_sends_the_recorded_actions_of_a_keypoint_recording(gesture):
    probe = replay_on_sim(gesture, 0)
    assert len(probe.sent) == math.ceil(EPISODE_S * FPS)


# -- the scripted expert as a teleoperator --------------------------------------------------------

EXPERT_FPS, EXPERT_S = 30, 0.5


def test_dexhand_expert_records_the_envs_expert_with_a_camera(tmp_path, hand_config):
    """lerobot-record --teleop.type=dexhand_expert on grasp_hold with the front camera: the
    actions are the expert's plan for the episode's object (planned again here, independently)."""
    from dexhand.envs.object_experts import ObjectExpert
    from dexhand.robots.sim.objects import sample_object

    root = tmp_path / "expert_rec"
    extra = {
        "teleop.type": "dexhand_expert",
        "robot.task": "grasp_hold",
        "robot.camera": "front",
        "dataset.fps": EXPERT_FPS,
    }
    args = [a for a in record_args(root, "grasp_hold", 2, EXPERT_S, **extra)]
    args = [a for a in args if not a.startswith("--teleop.source")]  # a gesture option
    with virtual_clock(EXPERT_FPS):
        run_native("record", args)
    ds = _load(root)
    assert ds.features["observation.images.front"]["shape"][:2] == (96, 128)
    assert ds.features["action"]["shape"] == (16,) and KEY not in ds.features
    assert tuple(ds[0]["observation.images.front"].shape) == (3, 96, 128)
    episode = _column(ds, "episode_index")
    state, action = _column(ds, "observation.state"), _column(ds, "action")
    expert = ObjectExpert("grasp_hold", hand_config)
    for ep in (0, 1):  # a new object each episode (scene_seed 0 + episode), planned anew
        s, a = state[episode == ep], action[episode == ep]
        assert len(a) == math.ceil(EXPERT_S * EXPERT_FPS)
        plan = expert.plan(s[0].astype(np.float64), sample_object("grasp", ep))
        np.testing.assert_allclose(a, plan[: len(a)], rtol=0, atol=1e-3)
    assert np.ptp(action, axis=0).max() > 5.0  # the expert moved the hand


def test_dexhand_expert_refuses_a_robot_without_an_object_scene():
    from dexhand.people.expert_teleop import DexHandExpert, DexHandExpertConfig
    from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig

    teleop = DexHandExpert(DexHandExpertConfig())
    with pytest.raises(ValueError, match="--robot.task"):
        teleop.bind_robot(DexHandSim(DexHandSimConfig()))
    with pytest.raises(ValueError, match="pinch_object"):
        DexHandExpertConfig(task="pinch_index")
