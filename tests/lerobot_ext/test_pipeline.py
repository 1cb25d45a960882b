"""Train and evaluate: lerobot-train / lerobot-eval / lerobot-rollout with the project's types."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pipeline_fixtures import make_expert_dataset, require_lerobot_datasets, run_native, train_dexbc

require_lerobot_datasets()

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402
from toy_dataset import TOY_TASKS, make_toy_dataset  # noqa: E402

from dexhand import lerobot_compat as compat  # noqa: E402
from dexhand.lerobot_ext.commands import evaluate as evaluate_cmd  # noqa: E402
from dexhand.lerobot_ext.commands import train as train_cmd  # noqa: E402
from dexhand.lerobot_ext.commands.pipeline_common import (  # noqa: E402
    lerobot_args,
    resolve_dataset,
    torch_threads,
)

FRAMES = 20


@pytest.fixture(scope="module")
def toy(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("toy") / "dexbc_toy"
    make_toy_dataset(root, episodes_per_task=1, n_frames=FRAMES)
    return root


EXPERT_EPISODES = 3  # per task
EXPERT_STEPS = 40  # the expert ramps over 20 steps, then holds: success by step 30
TRAIN_STEPS = 100  # measured: 60 steps already give 8/8 per task; 100 leaves a margin
PINCH = ("pinch_index", "pinch_middle", "pinch_ring")


@pytest.fixture(scope="module")
def expert(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("expert") / "dexbc_expert"
    assert make_expert_dataset(root, PINCH, EXPERT_EPISODES, EXPERT_STEPS) == 1.0
    return root


@pytest.fixture(scope="module")
def trained(expert, tmp_path_factory) -> Path:
    """lerobot-train --policy.type=dexbc, 100 steps on the expert's demonstrations."""
    out = tmp_path_factory.mktemp("train") / "run"
    with torch_threads(1):  # a tiny MLP: one thread, immune to the other processes
        return train_dexbc(expert, out, TRAIN_STEPS, log_freq=50)


def test_toy_dataset_loads_with_the_recorded_layout(toy, hand_config):
    ds = LeRobotDataset(f"local/{toy.name}", root=toy)
    names = [f"{n}.pos" for n in hand_config.joint_names]
    assert ds.features["observation.state"]["shape"] == (16,)
    assert ds.features["action"]["names"] == names
    assert ds.num_episodes == len(TOY_TASKS)
    assert ds.num_frames == len(TOY_TASKS) * FRAMES
    assert list(ds.meta.episodes["length"]) == [FRAMES] * len(TOY_TASKS)
    assert sorted(ds.meta.tasks.index) == sorted(TOY_TASKS)


def test_lerobot_train_dexbc_writes_a_loadable_checkpoint(trained):
    cfg = json.loads((trained / "config.json").read_text())
    assert cfg["type"] == "dexbc"
    assert cfg["tasks"] == list(PINCH)  # the task vocabulary is saved with the weights
    assert cfg["input_features"]["observation.state"]["shape"] == [16]
    assert (trained / "model.safetensors").stat().st_size > 10_000
    step = json.loads((trained.parent / "training_state" / "training_step.json").read_text())
    assert step["step"] == TRAIN_STEPS


MIN_SUCCESS = 0.75  # per task, 4 episodes; measured 1.0 (4/4 at seed 1000, 8/8 at seed 2000)
REACH_DEG = 5.0  # rollout: closest approach to the demonstrated pinch (measured below 1 deg)


def test_lerobot_eval_of_dexbc_trained_on_the_expert_succeeds(trained, tmp_path):
    out = tmp_path / "eval"
    with torch_threads(1), compat.rendered_episodes(0):  # no videos: rendering is slow on a CPU
        run_native(
            "eval",
            [
                f"--policy.path={trained}",
                "--policy.device=cpu",
                "--env.type=dexhand",
                "--env.task=" + ",".join(PINCH),
                "--env.episode_length=45",
                "--eval.n_episodes=4",
                "--eval.batch_size=4",
                "--eval.use_async_envs=false",
                "--seed=1000",
                f"--output_dir={out}",
            ],
        )
    table = evaluate_cmd.success_table(json.loads((out / "eval_info.json").read_text()))
    assert set(table) == set(PINCH)
    for task, row in table.items():
        assert row["episodes"] == 4
        assert row["success_rate"] >= MIN_SUCCESS, (task, row)


def test_lerobot_rollout_drives_dexhand_sim_into_the_demonstrated_pinch(trained, expert):
    """lerobot-rollout of the expert-trained dexbc on dexhand_sim reaches the expert's pose."""
    from dexhand.lerobot_ext.commands.replay import TrackingProbe, probed

    probe = TrackingProbe()
    import lerobot.rollout.context as context

    with torch_threads(1), probed(probe, context):
        run_native(
            "rollout",
            [
                "--robot.type=dexhand_sim",
                f"--policy.path={trained}",
                "--policy.device=cpu",
                "--task=pinch_middle",
                "--fps=30",
                "--duration=2.0",
                "--return_to_initial_position=false",
                "--play_sounds=false",
            ],
        )
    ds = LeRobotDataset(f"local/{expert.name}", root=expert)
    ep = np.asarray(ds.hf_dataset["episode_index"])
    act = np.stack([np.asarray(a) for a in ds.hf_dataset["action"]])
    meta = ds.meta.episodes
    finals = [
        act[ep == e][-1]
        for e, tasks in zip(meta["episode_index"], meta["tasks"], strict=True)
        if list(tasks) == ["pinch_middle"]
    ]
    assert len(finals) == EXPERT_EPISODES
    goal = np.mean(finals, axis=0)  # the expert's held pinch_middle pose
    names = list(ds.features["action"]["names"])
    seen = np.array([[o[k] for k in names] for o in probe.observed])
    assert len(probe.sent) >= 25  # 60 ticks in 2 s (fewer on busy cores); about 25 reach the pose
    closest = np.abs(seen - goal).max(axis=1).min()
    assert closest < REACH_DEG, closest


def test_dexhand_train_arguments(toy, tmp_path):
    args, out = train_cmd.train_args(toy, "dexbc", steps=7, output=tmp_path / "r")
    assert "--policy.type=dexbc" in args and "--steps=7" in args
    assert f"--dataset.root={toy}" in args and "--policy.push_to_hub=false" in args
    assert out == tmp_path / "r"
    assert "--log_freq=1" in args  # a short run prints its loss (the preset logs every 250)
    args, _ = train_cmd.train_args(toy, "dexbc", steps=100, output=tmp_path / "r")
    assert "--log_freq=10" in args
    args, _ = train_cmd.train_args(toy, "dexbc", steps=8000, output=tmp_path / "r")
    assert "--log_freq=250" in args
    args, _ = train_cmd.train_args(toy, "act", output=tmp_path / "a", extra=["--steps=3"])
    assert "--policy.pretrained_backbone_weights=null" in args
    assert args.count("--steps=3") == 1 and not any(a.startswith("--steps=2") for a in args)
    with pytest.raises(SystemExit, match="no LeRobot dataset"):
        train_cmd.train_args(tmp_path / "missing", "dexbc")
    with pytest.raises(SystemExit, match="no train preset"):
        train_cmd.train_args(toy, "nope")


def test_dataset_names_resolve_under_datasets():
    assert resolve_dataset("demo") == ("local/demo", Path("datasets/demo"))
    assert resolve_dataset("/data/x") == ("local/x", Path("/data/x"))
    with pytest.raises(ValueError, match="dataset name"):
        resolve_dataset(" ")


def test_lerobot_args_let_the_user_override_defaults():
    args = lerobot_args({"steps": 10, "policy.device": "cpu", "x": None}, ["--steps=3"])
    assert args == ["--policy.device=cpu", "--x=null", "--steps=3"]
    assert lerobot_args({"flag": True, "l": [1, 2]}) == ["--flag=true", "--l=[1,2]"]


def test_a_logged_stage_keeps_what_c_libraries_print_in_its_log(tmp_path, capfd):
    """libav's muxer notes (written on fd 2, not through Python) go to the stage's log, and the
    console is back after the stage."""
    import os

    from dexhand.lerobot_ext.commands.pipeline_common import logged

    log = tmp_path / "logs" / "stage.log"
    with logged(log):
        os.write(2, b"[mp4 @ 0x1] Starting second pass\n")
        os.write(1, b"a C-level line on stdout\n")
        print("a Python line")
    os.write(2, b"after the stage\n")
    text = log.read_text()
    assert "Starting second pass" in text and "C-level line" in text and "Python line" in text
    out, err = capfd.readouterr()
    assert "Starting second pass" not in err and "C-level" not in out
    assert "after the stage" in err
