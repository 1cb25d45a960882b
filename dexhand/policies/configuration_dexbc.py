"""Configuration of ``dexbc``: a small behaviour-cloning policy that trains in minutes on a CPU.

Registered as ``--policy.type=dexbc`` for ``lerobot-train`` / ``lerobot-eval`` (LeRobot resolves
``DexBCPolicy`` in the sibling ``modeling_dexbc`` module and ``make_dexbc_pre_post_processors`` in
``processor_dexbc`` by naming convention).

Inputs: ``observation.state`` (the 16 joint positions), ``observation.environment_state`` when
the dataset has it, every camera ``observation.images.<cam>`` the dataset has (each through its
own small CNN, see ``image_*`` below), and the episode's task text (one-hot over the tasks seen
in training, so one policy serves several tasks). Without an image feature the policy is the
state-based MLP exactly (same parameters, same numbers). Output: a chunk of ``chunk_size``
future actions, executed with temporal ensembling (one inference per step, deterministic) or as
open-loop chunks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig, CosineDecayWithWarmupSchedulerConfig
from lerobot.utils.constants import OBS_STATE

# The scheduler is fitted to the run's length: lerobot rescales warmup and decay when the run is
# shorter than ``num_decay_steps``, so a huge value means "decay over the whole run".
_DECAY_OVER_RUN = 1_000_000


@PreTrainedConfig.register_subclass("dexbc")
@dataclass
class DexBCConfig(PreTrainedConfig):
    """Hyper-parameters of the DexHand behaviour-cloning MLP.

    Args:
        chunk_size: number of future actions predicted per inference.
        n_action_steps: actions executed per inference when temporal ensembling is off.
        temporal_ensemble_coeff: recency weight k of the ensemble (weights exp(-k * age)); None
            executes ``n_action_steps`` of each chunk open loop instead.
        hidden_dim / n_layers: width and depth of the MLP trunk.
        task_embedding: condition on the task text (one-hot over ``tasks``).
        tasks: the task vocabulary, filled from the training dataset; saved with the checkpoint.
        input_noise_std: Gaussian noise added to the normalised state in training (makes the
            policy recover from small drifts, the usual failure of behaviour cloning).
        input_clip: normalised inputs are clamped to +-input_clip, so an out-of-distribution
            joint cannot blow the network up.
        std_floor_ratio: each feature's std is floored at this fraction of its largest std, so a
            joint that never moved in the demonstrations is not divided by ~0.
        image_channels: output channels of the per-camera CNN's 3x3 stride-2 convolutions
            (4 layers of 16-32-64-64: about 61k parameters, 1/16 of the resolution).
        image_pooling: "avg" (global average, one number per channel) or "spatial_softmax"
            (the expected x, y of each channel's activation: two per channel, position-exact).
        image_coords: append x/y coordinate planes to each image (CoordConv), so that global
            average pooling can still tell where in the image something is.
        image_shift_pad: random-shift augmentation in training (DrQ): each image is shifted by up
            to this many pixels, edges replicated; 0 turns it off. Inference sees the image as is.
        image_downsample: each image is average-pooled by this factor before the CNN (2: a
            96x128 camera is seen at 48x64, about 3x faster to train on a CPU); the shift
            augmentation then moves the pooled image.
        action_head: "regression" (one chunk) or "modes": ``n_modes`` chunks and a score each;
            a sample trains the mode nearest to it (winner takes all, relaxed) and the score
            learns which mode wins; inference executes the best-scored mode. Why: where the
            demonstrations choose between grasps (a finger used or not), regression averages
            them into a grasp nobody made.
        mode_score_weight: weight of the scores' cross-entropy against the chunk loss.
    """

    n_obs_steps: int = 1
    chunk_size: int = 10
    n_action_steps: int = 1
    temporal_ensemble_coeff: float | None = 0.2

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.MEAN_STD,  # per channel, from the dataset's image stats
            "STATE": NormalizationMode.MEAN_STD,
            "ENV": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    hidden_dim: int = 256
    n_layers: int = 3
    dropout: float = 0.0
    task_embedding: bool = True
    tasks: list[str] = field(default_factory=list)
    input_noise_std: float = 0.05
    input_clip: float = 10.0
    std_floor_ratio: float = 0.05
    loss: str = "l1"

    image_channels: list[int] = field(default_factory=lambda: [16, 32, 64, 64])
    image_pooling: str = "spatial_softmax"
    image_coords: bool = True
    image_shift_pad: int = 4
    image_downsample: int = 1
    action_head: str = "regression"
    n_modes: int = 4
    mode_score_weight: float = 0.1

    # Torch threads of the process the policy is built in (lerobot-train, -eval, -rollout): a
    # small model on a shared 2-core host runs 10x faster on one (21.7 vs 2.0 steps/s measured
    # beside another job). None keeps torch's default.
    torch_threads: int | None = 1

    optimizer_lr: float = 1e-3
    optimizer_weight_decay: float = 1e-4
    optimizer_grad_clip_norm: float = 10.0
    scheduler_warmup_fraction: float = 0.02
    scheduler_final_lr_fraction: float = 0.05

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {self.chunk_size}")
        if self.torch_threads is not None and self.torch_threads < 1:
            raise ValueError(f"torch_threads must be >= 1 or null, got {self.torch_threads}")
        if not 1 <= self.n_action_steps <= self.chunk_size:
            raise ValueError(
                f"n_action_steps must be in [1, chunk_size={self.chunk_size}], "
                f"got {self.n_action_steps}"
            )
        if self.temporal_ensemble_coeff is not None and self.n_action_steps != 1:
            raise ValueError(
                "temporal ensembling queries the policy every step: set n_action_steps=1 or "
                "temporal_ensemble_coeff=null"
            )
        if self.n_obs_steps != 1:
            raise ValueError(
                f"dexbc uses the current observation only; got n_obs_steps={self.n_obs_steps}"
            )
        if self.loss not in ("l1", "mse"):
            raise ValueError(f"loss must be 'l1' or 'mse', got {self.loss!r}")
        if self.n_layers < 1 or self.hidden_dim < 1:
            raise ValueError("n_layers and hidden_dim must be positive")
        if not self.image_channels or min(self.image_channels) < 1:
            raise ValueError(f"image_channels must be positive widths, got {self.image_channels}")
        if self.image_pooling not in ("avg", "spatial_softmax"):
            raise ValueError(
                f"image_pooling must be 'avg' or 'spatial_softmax', got {self.image_pooling!r}"
            )
        if self.image_downsample < 1:
            raise ValueError(f"image_downsample must be >= 1, got {self.image_downsample}")
        if self.action_head not in ("regression", "modes"):
            raise ValueError(
                f"action_head must be 'regression' or 'modes', got {self.action_head!r}"
            )
        if self.n_modes < 1 or self.mode_score_weight < 0:
            raise ValueError("n_modes must be >= 1 and mode_score_weight >= 0")
        if self.image_shift_pad < 0:
            raise ValueError(f"image_shift_pad must be >= 0, got {self.image_shift_pad}")

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig:
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=int(self.scheduler_warmup_fraction * _DECAY_OVER_RUN),
            num_decay_steps=_DECAY_OVER_RUN,
            peak_lr=self.optimizer_lr,
            decay_lr=self.optimizer_lr * self.scheduler_final_lr_fraction,
        )

    def validate_features(self) -> None:
        if OBS_STATE not in (self.input_features or {}):
            raise ValueError(f"dexbc needs '{OBS_STATE}' among the input features")
        if self.action_feature is None:
            raise ValueError("dexbc needs an 'action' output feature")
        for key, ft in self.image_features.items():
            if len(ft.shape) != 3:
                raise ValueError(f"dexbc: image feature {key!r} must be (C, H, W), got {ft.shape}")

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(self.chunk_size))

    @property
    def reward_delta_indices(self) -> None:
        return None
