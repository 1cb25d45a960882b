"""Policies that see: dexbc's image encoder, trained with lerobot-train on a dataset whose target
only the camera tells, run by lerobot-eval in the env; ACT and diffusion presets on images."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from pipeline_fixtures import require_lerobot_datasets, run_native, train_dexbc

require_lerobot_datasets()

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402
from toy_dataset import VISION_IMAGE_HW, make_toy_vision_dataset  # noqa: E402

from dexhand import lerobot_compat as compat  # noqa: E402
from dexhand.lerobot_ext.commands import evaluate as evaluate_cmd  # noqa: E402
from dexhand.lerobot_ext.commands import train as train_cmd  # noqa: E402
from dexhand.lerobot_ext.commands.pipeline_common import torch_threads  # noqa: E402
from dexhand.policies.configuration_dexbc import DexBCConfig  # noqa: E402
from dexhand.policies.modeling_dexbc import DexBCPolicy, random_shift  # noqa: E402

IMAGE = "observation.images.front"
TASKS = ["pinch_index", "pinch_middle", "pinch_ring"]


def _config(image_shape: tuple[int, ...] | None = (3, *VISION_IMAGE_HW), **kw) -> DexBCConfig:
    cfg = DexBCConfig(device="cpu", push_to_hub=False, **kw)
    cfg.input_features = {OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(16,))}
    if image_shape is not None:
        cfg.input_features[IMAGE] = PolicyFeature(type=FeatureType.VISUAL, shape=image_shape)
    cfg.output_features = {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(16,))}
    return cfg


# -- the encoder on its own ---------------------------------------------------------------------


def test_image_encoder_is_small():
    policy = DexBCPolicy(_config())
    n = sum(p.numel() for p in policy.image_encoders.parameters())
    assert 50_000 <= n <= 100_000, n  # the brief: a 3-4 layer CNN of 50-100k parameters


def test_a_state_only_model_has_no_encoder_and_the_numbers_it_had_before_cameras():
    """Fixed seed, 5 training steps (with input noise) and a prediction: the values printed by
    the code before the image encoder existed (commit 3124a1d), so the state path is unchanged."""
    torch.manual_seed(0)
    cfg = _config(image_shape=None, tasks=list(TASKS), chunk_size=4)
    one = {
        "min": np.full(16, -10.0, np.float32),
        "max": np.full(16, 90.0, np.float32),
        "mean": np.full(16, 40.0, np.float32),
        "std": np.full(16, 25.0, np.float32),
    }
    policy = DexBCPolicy(cfg, dataset_stats={OBS_STATE: dict(one), ACTION: dict(one)})
    assert not hasattr(policy, "image_encoders")
    g = torch.Generator().manual_seed(1)
    batch = {
        OBS_STATE: torch.randn(6, 16, generator=g),
        "task": TASKS * 2,
        ACTION: torch.randn(6, 4, 16, generator=g),
    }
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3)
    losses = []
    policy.train()
    for _ in range(5):
        loss, _ = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    policy.eval()
    chunk = policy.predict_action_chunk(batch)
    assert losses == pytest.approx([0.887558, 0.713726, 0.601546, 0.515427, 0.451129], abs=2e-5)
    before = [-0.762405, 0.810924, -1.257341, -0.074278, 0.488358, 0.815785]
    assert chunk[:, -1, 0].tolist() == pytest.approx(before, abs=2e-5)
    assert chunk.sum().item() == pytest.approx(17.54823, abs=1e-3)


def test_environment_state_and_image_both_feed_the_trunk():
    cfg = _config(hidden_dim=16, n_layers=1)
    cfg.input_features[OBS_ENV_STATE] = PolicyFeature(type=FeatureType.ENV, shape=(24,))
    policy = DexBCPolicy(cfg)
    last_width = cfg.image_channels[-1]
    assert policy.net[0].in_features == 16 + 24 + 2 * last_width  # spatial softmax: x, y each
    batch = {
        OBS_STATE: torch.zeros(2, 16),
        OBS_ENV_STATE: torch.zeros(2, 24),
        IMAGE: torch.rand(2, 1, 3, *VISION_IMAGE_HW),  # a time axis of 1 is accepted
    }
    assert policy.predict_action_chunk(batch).shape == (2, cfg.chunk_size, 16)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"image_pooling": "max"}, "image_pooling"),
        ({"image_channels": []}, "image_channels"),
        ({"image_shift_pad": -1}, "image_shift_pad"),
    ],
)
def test_config_rejects_bad_image_options(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DexBCConfig(**kwargs)


def test_config_rejects_an_image_that_is_not_chw():
    with pytest.raises(ValueError, match=r"\(C, H, W\)"):
        _config(image_shape=(96, 128)).validate_features()


def test_random_shift_is_an_integer_translation_with_replicated_edges():
    torch.manual_seed(3)
    pad = 2
    images = torch.rand(6, 3, 7, 9)
    shifted = random_shift(images, pad)
    padded = np.pad(images.numpy(), ((0, 0), (0, 0), (pad, pad), (pad, pad)), mode="edge")
    offsets = set()
    for i in range(len(images)):
        hits = [
            (dy, dx)
            for dy in range(2 * pad + 1)
            for dx in range(2 * pad + 1)
            if np.array_equal(shifted[i].numpy(), padded[i, :, dy : dy + 7, dx : dx + 9])
        ]
        assert len(hits) == 1, i  # exactly one window of the edge-padded image
        offsets.add(hits[0])
    assert len(offsets) > 1  # the offset is drawn per image
    assert torch.equal(random_shift(images, 0), images)


def test_inference_is_deterministic_and_training_augments():
    torch.manual_seed(0)
    policy = DexBCPolicy(_config(input_noise_std=0.0))
    batch = {OBS_STATE: torch.zeros(2, 16), IMAGE: torch.rand(2, 3, *VISION_IMAGE_HW)}
    first = policy.predict_action_chunk(batch)
    assert torch.equal(first, policy.predict_action_chunk(batch))
    policy.train()
    assert not torch.equal(policy._predict(batch, noise=True), policy._predict(batch, noise=True))


def test_a_missing_camera_is_named_with_the_env_option_that_renders_it():
    policy = DexBCPolicy(_config())
    with pytest.raises(KeyError, match="pixels_agent_pos"):
        policy.select_action({OBS_STATE: torch.zeros(1, 16)})


def test_save_and_load_round_trip_with_a_camera(tmp_path):
    torch.manual_seed(1)
    policy = DexBCPolicy(_config(hidden_dim=32, n_layers=1))
    policy.save_pretrained(tmp_path)
    loaded = DexBCPolicy.from_pretrained(tmp_path)
    batch = {OBS_STATE: torch.randn(2, 16), IMAGE: torch.rand(2, 3, *VISION_IMAGE_HW)}
    assert torch.equal(policy.predict_action_chunk(batch), loaded.predict_action_chunk(batch))


# -- the names a dexhand_sim recording and the env give the camera ------------------------------


def test_dexhand_sim_recording_and_env_name_and_shape_the_camera_alike():
    """What lerobot-record writes for dexhand_sim --robot.camera=front is what lerobot-eval's env
    processing (env_to_policy_features + preprocess_observation) hands the policy."""
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation
    from lerobot.utils.feature_utils import dataset_to_policy_features, hw_to_dataset_features

    from dexhand.envs import DexHandEnv, DexHandEnvConfig
    from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig

    robot = DexHandSim(DexHandSimConfig(camera="front"))
    recorded = dataset_to_policy_features(
        hw_to_dataset_features(robot.observation_features, "observation")
    )
    env_cfg = DexHandEnvConfig(task="pinch_index", obs_type="pixels_agent_pos")
    from_env = env_to_policy_features(env_cfg)
    visual = {k: v.shape for k, v in recorded.items() if v.type is FeatureType.VISUAL}
    assert visual == {IMAGE: (3, *VISION_IMAGE_HW)}
    assert {k: v.shape for k, v in from_env.items() if v.type is FeatureType.VISUAL} == visual
    assert recorded[OBS_STATE].shape == from_env[OBS_STATE].shape == (16,)

    env = DexHandEnv("pinch_index", obs_type="pixels_agent_pos", render_mode=None)
    obs, _ = env.reset(seed=0)
    env.close()
    batch = preprocess_observation({k: v for k, v in obs.items()})
    assert batch[IMAGE].shape == (1, 3, *VISION_IMAGE_HW)
    assert batch[IMAGE].dtype == torch.float32 and 0.0 <= batch[IMAGE].min() <= 1.0


# -- lerobot-train on images, then lerobot-eval ---------------------------------------------------

EPISODES_PER_TARGET = 4
FRAMES = 30
TRAIN_STEPS = 60  # measured: the image decides the action from about 20 steps on; 60 for margin


@pytest.fixture(scope="module")
def vision_toy(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("vision") / "dexbc_toy_vision"
    make_toy_vision_dataset(root, episodes_per_target=EPISODES_PER_TARGET, n_frames=FRAMES)
    return root


@pytest.fixture(scope="module")
def vision_trained(vision_toy, tmp_path_factory) -> Path:
    """lerobot-train --policy.type=dexbc on the camera dataset, 60 steps at batch 32."""
    out = tmp_path_factory.mktemp("train_vision") / "run"
    with torch_threads(1):
        return train_dexbc(vision_toy, out, TRAIN_STEPS, log_freq=20)


def _load(path: Path):
    from lerobot.policies.factory import make_pre_post_processors

    policy = DexBCPolicy.from_pretrained(path)
    policy.eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(path))
    return policy, pre, post


def test_the_vision_toy_needs_the_image(vision_toy):
    """Its two kinds of episode start from the same state; only the marker tells them apart."""
    ds = LeRobotDataset(f"local/{vision_toy.name}", root=vision_toy)
    assert ds.features[IMAGE]["shape"] == (*VISION_IMAGE_HW, 3)
    ep = np.asarray(ds.hf_dataset["episode_index"])
    first = [int(np.flatnonzero(ep == e)[0]) for e in range(ds.num_episodes)]
    states = np.stack([np.asarray(ds.hf_dataset["observation.state"][i]) for i in first])
    assert np.array_equal(states, np.zeros_like(states))
    w = VISION_IMAGE_HW[1]
    for e, i in enumerate(first):
        # The square's channels sum to (230 + 200 + 60) / 255 = 1.92, the background's to < 0.7.
        marker = ds[i][IMAGE].sum(0) > 1.5
        cols = np.flatnonzero(marker.any(0).numpy())
        assert len(cols) == 16 and int(marker.sum()) == 16 * 16, e
        assert (cols < w // 2).all() if e % 2 == 0 else (cols >= w // 2).all(), e


def test_lerobot_train_dexbc_on_images_lowers_the_loss(vision_trained, vision_toy):
    """Loss of the trained policy vs a fresh one of the same config, on a quarter of the frames."""
    cfg = json.loads((vision_trained / "config.json").read_text())
    assert cfg["input_features"][IMAGE] == {"type": "VISUAL", "shape": [3, *VISION_IMAGE_HW]}
    assert cfg["normalization_mapping"]["VISUAL"] == "MEAN_STD"
    policy, pre, _ = _load(vision_trained)
    torch.manual_seed(0)
    fresh = DexBCPolicy(policy.config)
    fresh.eval()
    fps = json.loads((vision_toy / "meta" / "info.json").read_text())["fps"]
    steps = [i / fps for i in range(policy.config.chunk_size)]
    ds = LeRobotDataset(
        f"local/{vision_toy.name}", root=vision_toy, delta_timestamps={ACTION: steps}
    )
    frames = [ds[i] for i in range(0, len(ds), 4)]  # a quarter: all phases of every episode
    batch = {k: torch.stack([f[k] for f in frames]) for k in (OBS_STATE, IMAGE, ACTION)}
    batch["action_is_pad"] = torch.stack([f["action_is_pad"] for f in frames])
    batch = pre(batch)
    with torch.no_grad():
        trained_loss = policy.forward(batch)[0].item()
        fresh_loss = fresh.forward(batch)[0].item()
    assert trained_loss < 0.4 * fresh_loss, (trained_loss, fresh_loss)  # measured 0.19


def test_trained_dexbc_acts_on_what_the_image_shows(vision_trained, vision_toy):
    """From the one start state of every episode, each marker image sends the hand towards its
    own target: the same state with the other episode's image goes to the other target."""
    policy, pre, post = _load(vision_trained)
    ds = LeRobotDataset(f"local/{vision_toy.name}", root=vision_toy)
    ep = np.asarray(ds.hf_dataset["episode_index"])
    starts = [int(np.flatnonzero(ep == e)[0]) for e in (0, 1)]  # one episode of each target
    state = ds[starts[0]][OBS_STATE]  # = ds[starts[1]]'s (test_the_vision_toy_needs_the_image)
    chunk = policy.config.chunk_size
    # What each demonstration did at the chunk's last step, and the joints where they differ.
    demo = np.stack([np.asarray(ds.hf_dataset[ACTION][i + chunk - 1]) for i in starts])
    moving = np.flatnonzero(np.abs(demo[0] - demo[1]) > 5.0)
    assert len(moving) >= 4
    for shown in (0, 1):
        obs = pre({OBS_STATE: state, IMAGE: ds[starts[shown]][IMAGE], "task": ds[0]["task"]})
        last = post(policy.predict_action_chunk(obs)[:, -1]).numpy()[0]
        own, other = demo[shown][moving], demo[1 - shown][moving]
        # 1: at the shown image's demonstration, 0: at the other one's, 0.5: a blind average.
        progress = float(
            np.dot(last[moving] - other, own - other) / np.dot(own - other, own - other)
        )
        assert progress > MIN_PROGRESS, (shown, progress)


MIN_PROGRESS = 0.75  # measured 0.91 and 1.13 after 60 steps; a policy blind to the image: 0.5


def test_lerobot_eval_runs_the_image_policy_in_the_env(vision_trained, tmp_path):
    """The checkpoint trained on observation.images.front runs in the dexhand env unconverted:
    the env's pixels/front reaches the policy as observation.images.front (no success expected:
    the toy's targets are not the env task's)."""
    out = tmp_path / "eval"
    with torch_threads(1), compat.rendered_episodes(0):
        run_native(
            "eval",
            [
                f"--policy.path={vision_trained}",
                "--policy.device=cpu",
                "--env.type=dexhand",
                "--env.task=pinch_index",
                "--env.obs_type=pixels_agent_pos",
                "--env.episode_length=8",
                "--eval.n_episodes=2",
                "--eval.batch_size=2",
                "--eval.use_async_envs=false",
                "--seed=1000",
                f"--output_dir={out}",
            ],
        )
    table = evaluate_cmd.success_table(json.loads((out / "eval_info.json").read_text()))
    assert table["pinch_index"]["episodes"] == 2


# -- ACT and diffusion: the presets train from images + state, offline ---------------------------


@pytest.mark.parametrize("preset", ["act", "diffusion"])
def test_preset_trains_from_images_and_state_offline(preset, vision_toy, tmp_path):
    args, out = train_cmd.train_args(
        vision_toy,
        preset,
        steps=2,
        batch_size=4,
        output=tmp_path / preset,
        extra=["--num_workers=0", "--save_freq=2", "--log_freq=1", "--policy.device=cpu"],
    )
    with torch_threads(2):
        run_native("train", args)
    model = out / "checkpoints" / "last" / "pretrained_model"
    cfg = json.loads((model / "config.json").read_text())
    assert cfg["type"] == preset
    assert cfg["pretrained_backbone_weights"] is None  # nothing downloaded
    assert cfg["input_features"][IMAGE]["shape"] == [3, *VISION_IMAGE_HW]
    assert cfg["input_features"][OBS_STATE]["shape"] == [16]
    step = json.loads((model.parent / "training_state" / "training_step.json").read_text())
    assert step["step"] == 2
