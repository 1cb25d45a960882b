"""Train and evaluate: lerobot-train / lerobot-eval / lerobot-rollout with the project's types."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pipeline_fixtures import require_lerobot_datasets, run_native

require_lerobot_datasets()

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

from dexhand.lerobot_ext import compat  # noqa: E402
from dexhand.lerobot_ext.commands import evaluate as evaluate_cmd  # noqa: E402
from dexhand.lerobot_ext.commands import train as train_cmd  # noqa: E402
from dexhand.lerobot_ext.commands.pipeline_common import lerobot_args, resolve_dataset  # noqa: E402
from dexhand.policies.toy_dataset import TOY_TASKS, make_toy_dataset  # noqa: E402

FRAMES = 20


@pytest.fixture(scope="module")
def toy(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("toy") / "dexbc_toy"
    make_toy_dataset(root, episodes_per_task=1, n_frames=FRAMES)
    return root


@pytest.fixture(scope="module")
def trained(toy, tmp_path_factory) -> Path:
    """lerobot-train --policy.type=dexbc, 4 steps on the toy dataset."""
    out = tmp_path_factory.mktemp("train") / "run"
    run_native(
        "train",
        [
            "--policy.type=dexbc",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--policy.hidden_dim=32",
            f"--dataset.repo_id=local/{toy.name}",
            f"--dataset.root={toy}",
            f"--output_dir={out}",
            "--steps=4",
            "--batch_size=8",
            "--save_freq=4",
            "--log_freq=2",
            "--num_workers=0",
            "--env_eval_freq=0",
            "--wandb.enable=false",
        ],
    )
    return out / "checkpoints" / "last" / "pretrained_model"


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
    assert cfg["tasks"] == list(TOY_TASKS)  # the task vocabulary is saved with the weights
    assert cfg["input_features"]["observation.state"]["shape"] == [16]
    assert (trained / "model.safetensors").stat().st_size > 10_000
    step = json.loads((trained.parent / "training_state" / "training_step.json").read_text())
    assert step["step"] == 4


def test_lerobot_eval_runs_dexbc_in_the_dexhand_env(trained, tmp_path):
    out = tmp_path / "eval"
    with compat.rendered_episodes(0):  # rendering is slow on a CPU; not needed here
        run_native(
            "eval",
            [
                f"--policy.path={trained}",
                "--policy.device=cpu",
                "--env.type=dexhand",
                "--env.task=pinch_index,pinch_ring",
                "--env.episode_length=12",
                "--eval.n_episodes=2",
                "--eval.batch_size=2",
                "--eval.use_async_envs=false",
                f"--output_dir={out}",
            ],
        )
    table = evaluate_cmd.success_table(json.loads((out / "eval_info.json").read_text()))
    assert set(table) == {"pinch_index", "pinch_ring"}
    for row in table.values():
        assert row["episodes"] == 2
        assert 0.0 <= row["success_rate"] <= 1.0


def test_lerobot_rollout_drives_dexhand_sim_with_dexbc(trained):
    from dexhand.lerobot_ext.commands.replay import TrackingProbe, probed

    probe = TrackingProbe()
    import lerobot.rollout.context as context

    with probed(probe, context):
        run_native(
            "rollout",
            [
                "--robot.type=dexhand_sim",
                f"--policy.path={trained}",
                "--policy.device=cpu",
                "--task=pinch_middle",
                "--fps=30",
                "--duration=0.5",
                "--play_sounds=false",
            ],
        )
    assert len(probe.sent) >= 5  # about 15 ticks in 0.5 s; fewer when the cores are busy
    sent = np.array([list(a.values()) for a in probe.sent])
    assert np.isfinite(sent).all()


def test_dexhand_train_arguments(toy, tmp_path):
    args, out = train_cmd.train_args(toy, "dexbc", steps=7, output=tmp_path / "r")
    assert "--policy.type=dexbc" in args and "--steps=7" in args
    assert f"--dataset.root={toy}" in args and "--policy.push_to_hub=false" in args
    assert out == tmp_path / "r"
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
