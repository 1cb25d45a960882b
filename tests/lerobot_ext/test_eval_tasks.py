"""``dexhand eval`` without ``--tasks`` evaluates the tasks the policy was trained on."""

from __future__ import annotations

import json

import pandas as pd

from dexhand.lerobot_ext.commands.evaluate import policy_tasks
from dexhand.tasks import TASK_DESCRIPTIONS


def test_a_dexbc_policy_names_its_training_tasks(tmp_path):
    texts = [TASK_DESCRIPTIONS["pinch_index"], TASK_DESCRIPTIONS["pinch_middle"]]
    (tmp_path / "config.json").write_text(json.dumps({"type": "dexbc", "tasks": texts}))
    assert policy_tasks(tmp_path) == ["pinch_index", "pinch_middle"]


def test_another_policy_names_its_dataset_tasks_and_free_text_is_left_out(tmp_path):
    root = tmp_path / "data"
    (root / "meta").mkdir(parents=True)
    texts = [TASK_DESCRIPTIONS["grasp_hold"], "wave at the camera"]
    pd.DataFrame({"task_index": [0, 1]}, index=texts).to_parquet(root / "meta" / "tasks.parquet")
    policy = tmp_path / "policy"
    policy.mkdir()
    (policy / "config.json").write_text(json.dumps({"type": "act"}))
    (policy / "train_config.json").write_text(json.dumps({"dataset": {"root": str(root)}}))
    assert policy_tasks(policy) == ["grasp_hold"]
    assert policy_tasks(tmp_path / "missing") == []


def test_dexbc_sets_its_torch_threads_where_it_is_built():
    """Every entry point (lerobot-train, -eval, -rollout, dexhand train --resume) builds the
    policy, so the one-thread default holds for all of them; a bad count is refused."""
    import pytest
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature

    from dexhand.policies.configuration_dexbc import DexBCConfig
    from dexhand.policies.modeling_dexbc import DexBCPolicy

    features = {
        "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(16,)),
    }
    action = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(16,))}
    saved = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        DexBCPolicy(DexBCConfig(input_features=features, output_features=action,
                                task_embedding=False))  # fmt: skip
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(saved)
    with pytest.raises(ValueError, match="torch_threads"):
        DexBCConfig(torch_threads=0)
