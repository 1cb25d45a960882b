"""dexbc speed: training updates/s, inference latency, and lerobot's dataset sample rate.

Why these three: a dexbc training step is (batch_size x dataset sample) + one update, so the
two numbers together predict `lerobot-train` throughput; inference must fit in one 30 Hz tick.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_STATE

from dexhand.policies.configuration_dexbc import DexBCConfig
from dexhand.policies.modeling_dexbc import DexBCPolicy
from dexhand.robots.model.hand_config import load_hand_config
from dexhand.tasks import PINCH_TASK_NAMES

TASKS = list(PINCH_TASK_NAMES)
N_JOINTS = len(load_hand_config().joint_names)
BATCH = 64
# The toy dataset is test code (tests/toy_dataset.py). Not importable as ``tests.toy_dataset``:
# draccus installs a top-level ``tests`` package in site-packages, which shadows the repo's.
TESTS_DIR = Path(__file__).resolve().parents[1] / "tests"


def _policy() -> DexBCPolicy:
    cfg = DexBCConfig(device="cpu", push_to_hub=False, tasks=list(TASKS))
    cfg.input_features = {OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(N_JOINTS,))}
    cfg.output_features = {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(N_JOINTS,))}
    return DexBCPolicy(cfg)


def _update_rate(policy: DexBCPolicy, threads: int, steps: int = 200) -> float:
    torch.set_num_threads(threads)
    batch = {
        OBS_STATE: torch.randn(BATCH, N_JOINTS),
        ACTION: torch.randn(BATCH, policy.config.chunk_size, N_JOINTS),
        "action_is_pad": torch.zeros(BATCH, policy.config.chunk_size, dtype=torch.bool),
        "task": [TASKS[i % len(TASKS)] for i in range(BATCH)],
    }
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-3)
    policy.train()
    for i in range(steps + 20):
        if i == 20:
            start = time.perf_counter()
        loss, _ = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return steps / (time.perf_counter() - start)


def _inference_ms(policy: DexBCPolicy, calls: int = 300) -> dict[str, float]:
    torch.set_num_threads(1)
    policy.reset()
    obs = {OBS_STATE: torch.randn(1, N_JOINTS), "task": [TASKS[1]]}
    times = []
    for _ in range(calls):
        t = time.perf_counter()
        policy.select_action(obs)
        times.append(1000 * (time.perf_counter() - t))
    times.sort()
    return {"median": statistics.median(times), "p95": times[int(0.95 * len(times))]}


def _sample_ms(samples: int = 300) -> float | None:
    """Per-sample cost of LeRobotDataset.__getitem__ with dexbc's 10-step action window."""
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ImportError:
        return None
    if str(TESTS_DIR) not in sys.path:
        sys.path.insert(0, str(TESTS_DIR))
    from toy_dataset import make_toy_dataset

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "toy"
        make_toy_dataset(root, episodes_per_task=2, n_frames=50)
        ds = LeRobotDataset(
            "local/toy", root=root, delta_timestamps={ACTION: [i / 30 for i in range(10)]}
        )
        ds[0]
        start = time.perf_counter()
        for i in range(samples):
            ds[i % len(ds)]
        return 1000 * (time.perf_counter() - start) / samples


def run() -> dict:
    saved = torch.get_num_threads()
    policy = _policy()
    try:
        result = {
            "params": sum(p.numel() for p in policy.parameters()),
            "batch_size": BATCH,
            "update_steps_per_s_1_thread": round(_update_rate(policy, 1), 1),
            "update_steps_per_s_2_threads": round(_update_rate(policy, 2, steps=40), 1),
            "select_action_ms": {k: round(v, 3) for k, v in _inference_ms(policy).items()},
        }
    finally:
        torch.set_num_threads(saved)
    sample = _sample_ms()
    if sample is not None:
        result["dataset_sample_ms"] = round(sample, 2)
        result["predicted_lerobot_train_steps_per_s_no_workers"] = round(
            1000 / (BATCH * sample + 1000 / result["update_steps_per_s_1_thread"]), 2
        )
    return result
