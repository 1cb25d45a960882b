"""The dexbc policy on its own: config checks, task matching, ensembling, learning, save/load."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from dexhand.policies.configuration_dexbc import DexBCConfig
from dexhand.policies.modeling_dexbc import DexBCPolicy, TaskVocabulary, TemporalEnsembler
from dexhand.policies.processor_dexbc import floor_stats, make_dexbc_pre_post_processors

TASKS = ["pinch_index", "pinch_middle", "pinch_ring"]


def _config(**kw) -> DexBCConfig:
    cfg = DexBCConfig(device="cpu", push_to_hub=False, tasks=list(TASKS), **kw)
    cfg.input_features = {OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(16,))}
    cfg.output_features = {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(16,))}
    return cfg


def _stats(lo: float = -10.0, hi: float = 90.0) -> dict:
    one = {
        "min": np.full(16, lo, np.float32),
        "max": np.full(16, hi, np.float32),
        "mean": np.full(16, (lo + hi) / 2, np.float32),
        "std": np.full(16, (hi - lo) / 4, np.float32),
    }
    return {OBS_STATE: dict(one), ACTION: dict(one)}


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"chunk_size": 0}, "chunk_size"),
        ({"n_action_steps": 11, "temporal_ensemble_coeff": None}, "n_action_steps"),
        ({"n_action_steps": 5}, "temporal ensembling"),
        ({"n_obs_steps": 2}, "n_obs_steps"),
        ({"loss": "huber"}, "loss"),
        ({"action_head": "gmm"}, "action_head"),
        ({"n_modes": 0}, "n_modes"),
    ],
)
def test_config_rejects_bad_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DexBCConfig(**kwargs)


def test_config_accepts_image_datasets():
    """Cameras are inputs (tests/policies/test_vision_policy.py); the state stays required."""
    cfg = _config()
    cfg.input_features["observation.images.front"] = PolicyFeature(
        type=FeatureType.VISUAL, shape=(3, 96, 128)
    )
    cfg.validate_features()
    del cfg.input_features[OBS_STATE]
    with pytest.raises(ValueError, match="observation.state"):
        cfg.validate_features()


def test_chunk_indices_follow_chunk_size():
    cfg = DexBCConfig(chunk_size=4)
    assert cfg.action_delta_indices == [0, 1, 2, 3]
    assert cfg.observation_delta_indices is None


def test_task_vocabulary_matches_rewording_and_refuses_to_guess():
    vocab = TaskVocabulary(TASKS)
    assert vocab.index("pinch_middle") == 1
    assert vocab.index("Pinch the ring fingertip and the thumb tip together and hold.") == 2
    with pytest.raises(ValueError, match="matches none"):
        vocab.index("pinch")  # equally close to all three
    with pytest.raises(ValueError, match="matches none"):
        vocab.index("wave hello")


def test_temporal_ensembler_weights_recent_predictions_most():
    k = 0.5
    ens = TemporalEnsembler(coeff=k, chunk_size=3)
    first = torch.tensor([[[1.0], [2.0], [3.0]]])  # (B=1, H=3, A=1)
    second = torch.tensor([[[10.0], [20.0], [30.0]]])
    assert ens.update(first).item() == pytest.approx(1.0)
    # step 1: the first chunk's 2nd entry (age 1, weight e^-k) and the second's 1st (weight 1)
    w = math.exp(-k)
    expected = (w * 2.0 + 10.0) / (w + 1.0)
    assert ens.update(second).item() == pytest.approx(expected, rel=1e-6)
    ens.reset()
    assert ens.update(second).item() == pytest.approx(10.0)


def test_floor_stats_lifts_tiny_std_and_widens_range():
    stats = _stats()
    stats[ACTION]["std"][3] = 1e-9
    stats[ACTION]["min"][3] = stats[ACTION]["max"][3] = 5.0
    out = floor_stats(stats, [ACTION], ratio=0.1)
    assert out[ACTION]["std"][3] == pytest.approx(2.5)  # 0.1 * max std (25)
    assert out[ACTION]["max"][3] - out[ACTION]["min"][3] == pytest.approx(2.5)
    assert stats[ACTION]["std"][3] == pytest.approx(1e-9)  # the input is not modified
    assert floor_stats(None, [ACTION], 0.1) is None


@pytest.fixture
def one_thread():
    """Tiny networks: one thread is fastest, and immune to other processes on the cores."""
    saved = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(saved)


def test_policy_learns_task_conditioned_targets(one_thread):
    torch.manual_seed(0)
    cfg = _config(chunk_size=4, hidden_dim=64, n_layers=2, input_noise_std=0.0)
    policy = DexBCPolicy(cfg, dataset_stats=_stats())
    targets = torch.tensor([[-1.0], [0.0], [1.0]]).repeat(1, 16)  # one per task (normalised)
    tasks = TASKS * 8
    batch = {
        OBS_STATE: torch.zeros(len(tasks), 16),  # same state: only the task tells them apart
        ACTION: targets[[TASKS.index(t) for t in tasks]].unsqueeze(1).repeat(1, 4, 1),
        "task": tasks,
    }
    opt = torch.optim.Adam(policy.parameters(), lr=3e-3)
    first = policy.forward(batch)[0].item()
    for _ in range(150):
        loss, _ = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.05 * first
    policy.reset()
    act = policy.select_action({OBS_STATE: torch.zeros(3, 16), "task": TASKS})
    assert act.shape == (3, 16)
    assert torch.allclose(act[:, 0], targets[:, 0], atol=0.1)


@pytest.mark.parametrize("head", ["regression", "modes"])
def test_the_modes_head_commits_to_one_of_two_demonstrated_grasps(one_thread, head):
    """The same observation, demonstrated two ways (a finger closed to +1 or left at -1,
    one in three times): regression (MSE) lands between the two; the modes head returns one of
    the demonstrated chunks, the more frequent."""
    torch.manual_seed(0)
    cfg = _config(chunk_size=2, hidden_dim=32, n_layers=2, input_noise_std=0.0, loss="mse")
    cfg.action_head, cfg.n_modes, cfg.tasks = head, 3, []
    policy = DexBCPolicy(cfg, dataset_stats=_stats())
    closed = torch.tensor([1.0] * 3 + [-1.0] * 6)  # two of three demonstrations close
    action = torch.zeros(len(closed), 2, 16)
    action[:, :, 0] = closed[:, None]
    batch = {OBS_STATE: torch.zeros(len(closed), 16), ACTION: action}
    opt = torch.optim.Adam(policy.parameters(), lr=3e-3)
    for _ in range(300):
        loss, _ = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    chunk = policy.predict_action_chunk({OBS_STATE: torch.zeros(1, 16)})
    finger, others = chunk[0, :, 0], chunk[0, :, 1:]
    if head == "modes":
        assert torch.allclose(finger, torch.full((2,), -1.0), atol=0.05)
    else:  # the mean, -1/3: a finger half way, which no demonstration did
        assert torch.allclose(finger, torch.full((2,), -1 / 3), atol=0.1)
    assert others.abs().max() < 0.05


def test_predictions_are_clamped_to_the_demonstrated_range():
    cfg = _config(chunk_size=2, hidden_dim=16, n_layers=1)
    policy = DexBCPolicy(cfg, dataset_stats=_stats())
    with torch.no_grad():
        policy.net[-1].bias.fill_(1e6)  # a wildly wrong network
    chunk = policy.predict_action_chunk({OBS_STATE: torch.zeros(1, 16), "task": ["pinch_ring"]})
    # 90 deg max + 5 % margin of the 100 deg range = 95 deg -> (95 - 40) / 25 normalised
    assert torch.allclose(chunk, torch.full_like(chunk, (95.0 - 40.0) / 25.0))


def test_multi_task_policy_needs_the_task():
    policy = DexBCPolicy(_config(hidden_dim=16, n_layers=1), dataset_stats=_stats())
    with pytest.raises(ValueError, match="no 'task'"):
        policy.select_action({OBS_STATE: torch.zeros(1, 16)})


def test_environment_state_is_an_input_when_present():
    cfg = _config(hidden_dim=16, n_layers=1)
    cfg.input_features[OBS_ENV_STATE] = PolicyFeature(type=FeatureType.ENV, shape=(24,))
    policy = DexBCPolicy(cfg)
    assert policy.net[0].in_features == 16 + 24 + 3
    out = policy.predict_action_chunk(
        {OBS_STATE: torch.zeros(2, 16), OBS_ENV_STATE: torch.zeros(2, 24), "task": TASKS[:2]}
    )
    assert out.shape == (2, cfg.chunk_size, 16)


def test_save_and_load_round_trip(tmp_path):
    torch.manual_seed(1)
    cfg = _config(hidden_dim=32, n_layers=2)
    policy = DexBCPolicy(cfg, dataset_stats=_stats())
    policy.save_pretrained(tmp_path)
    loaded = DexBCPolicy.from_pretrained(tmp_path)
    assert loaded.config.tasks == TASKS
    batch = {OBS_STATE: torch.randn(2, 16), "task": ["pinch_index", "pinch_ring"]}
    assert torch.allclose(policy.predict_action_chunk(batch), loaded.predict_action_chunk(batch))
    assert torch.isfinite(loaded.action_high).all()  # the clamp came back with the weights


def test_processors_normalise_with_floored_stats():
    cfg = _config()
    assert cfg.normalization_mapping["STATE"] is NormalizationMode.MEAN_STD
    stats = _stats()
    stats[OBS_STATE]["std"][0] = 0.0
    pre, post = make_dexbc_pre_post_processors(cfg, dataset_stats=stats)
    state = torch.full((16,), 40.0)
    state[0] = 42.5
    out = pre({OBS_STATE: state, "task": "pinch_index"})
    assert out[OBS_STATE].shape == (1, 16)
    # joint 0: (42.5 - 40) / floored std (0.05 * 25 = 1.25) = 2
    assert out[OBS_STATE][0, 0].item() == pytest.approx(2.0, rel=1e-4)
    assert post(torch.zeros(1, 16)).flatten().tolist() == pytest.approx([40.0] * 16)
