"""``DexBCPolicy``: an MLP from (state, env state, task) to a chunk of future actions.

Reason for the length (about 430 lines): the policy and the parts saved in its checkpoint
(task vocabulary, image encoder, ensembler, the two action heads) are read together.

Why this shape: the DexHand demonstrations are smooth joint-space trajectories whose only
ambiguity is *which* task is being done (every pinch starts from the same open hand), so a
task-conditioned MLP on normalised joint positions is enough, trains in a few minutes on a CPU
and is deterministic at inference. Predicting a chunk of actions and blending the overlapping
predictions (temporal ensembling) smooths the commands and averages out single-step errors.

Batches come normalised from ``processor_dexbc``; predictions are normalised actions, which the
post-processor maps back to joint degrees. Predictions are clamped to the range of actions seen
in training (plus a margin), and a non-finite prediction raises instead of reaching a motor.

With cameras (``observation.images.<cam>``) each image goes through its own :class:`ImageEncoder`
(a 4-layer stride-2 CNN, about 61k parameters, spatial-softmax pooled) whose features join the
state's before the MLP: the object's shape, size and place are what the joint state cannot tell.

``action_head="modes"`` predicts several chunks and a score each (relaxed winner-takes-all: a
demonstration trains the chunk nearest to it, the score learns which one that is) and executes
the best-scored one: demonstrations that choose between grasps are not averaged into a grasp
none of them made.
"""

from __future__ import annotations

import logging
import re
from collections import deque
from typing import Any

import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from torch import Tensor, nn
from torch.nn import functional as F

from .configuration_dexbc import DexBCConfig
from .processor_dexbc import floor_stats

logger = logging.getLogger(__name__)

_ACTION_MARGIN = 0.05  # predictions may exceed the demonstrated range by 5 % of it
_NORM_EPS = 1e-8  # LeRobot's NormalizerProcessorStep eps, to reproduce its mapping
# Several modes: the share of each sample's loss the modes that did not win it get, together
# (relaxed winner-takes-all: a mode that never wins still moves toward the data, not dies).
_LOSER_SHARE = 0.05


def _tokens(text: str) -> frozenset[str]:
    return frozenset(t for t in re.split(r"[^a-z0-9]+", text.lower()) if t)


class TaskVocabulary:
    """Maps task texts to indices of ``tasks``, tolerating rewording between dataset and env.

    Exact (case/punctuation-insensitive) matches win; otherwise the task sharing the most words
    with the query is taken, provided it is the unique best (so "pinch_index" finds
    "pinch index finger and thumb" but never guesses between equally good candidates).
    """

    def __init__(self, tasks: list[str]):
        self.tasks = list(tasks)
        self._token_sets = [_tokens(t) for t in self.tasks]
        self._cache: dict[str, int] = {}

    def __len__(self) -> int:
        return len(self.tasks)

    def index(self, text: str) -> int:
        if text not in self._cache:
            self._cache[text] = self._match(text)
        return self._cache[text]

    def _match(self, text: str) -> int:
        query = _tokens(text)
        for i, toks in enumerate(self._token_sets):
            if toks == query:
                return i
        scores = [len(query & toks) for toks in self._token_sets]
        best = max(scores, default=0)
        if best > 0 and scores.count(best) == 1:
            i = scores.index(best)
            logger.info("dexbc: task %r matched to training task %r", text, self.tasks[i])
            return i
        raise ValueError(
            f"dexbc: task {text!r} matches none of the training tasks {self.tasks} "
            "(pass the task text the policy was trained with; dexhand eval without --tasks "
            "evaluates the policy's own tasks)"
        )


class ImageEncoder(nn.Module):
    """Small CNN: (B, C, H, W) normalised image -> (B, out_dim) features.

    3x3 stride-2 convolutions with GroupNorm and GELU, then global average pooling or a spatial
    softmax. Why this size: a CPU trains it in minutes (about 11 M multiply-adds per 96x128
    image) and the scenes are simple renders, not natural images that would need a ResNet.
    """

    def __init__(self, in_channels: int, channels: list[int], pooling: str, coords: bool):
        super().__init__()
        self.coords = coords
        layers: list[nn.Module] = []
        dim = in_channels + (2 if coords else 0)
        for width in channels:
            groups = max(1, width // 8)
            layers += [nn.Conv2d(dim, width, 3, stride=2, padding=1), nn.GroupNorm(groups, width)]
            layers.append(nn.GELU())
            dim = width
        self.conv = nn.Sequential(*layers)
        self.pooling = pooling
        self.out_dim = dim * (2 if pooling == "spatial_softmax" else 1)

    def forward(self, image: Tensor) -> Tensor:
        if self.coords:
            image = torch.cat([image, _coord_planes(image)], dim=1)
        fmap = self.conv(image)
        if self.pooling == "avg":
            return fmap.mean(dim=(-2, -1))
        b, c, h, w = fmap.shape  # spatial softmax: each channel's expected (x, y) in [-1, 1]
        attention = torch.softmax(fmap.reshape(b, c, h * w), dim=-1).reshape(b, c, h, w)
        grid = _coord_planes(fmap[:, :1])  # (B, 2, h, w): x then y
        xy = torch.einsum("bchw,bkhw->bck", attention, grid)
        return xy.reshape(b, 2 * c)


def _coord_planes(like: Tensor) -> Tensor:
    """(B, 2, H, W) planes of x and y running over [-1, 1], on ``like``'s device and dtype."""
    b, _, h, w = like.shape
    ys = torch.linspace(-1.0, 1.0, h, device=like.device, dtype=like.dtype)
    xs = torch.linspace(-1.0, 1.0, w, device=like.device, dtype=like.dtype)
    grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([grid_x, grid_y]).expand(b, 2, h, w)


def random_shift(images: Tensor, pad: int) -> Tensor:
    """Each image of (B, C, H, W) shifted by an integer offset in [-pad, pad]^2, edges replicated.

    DrQ's augmentation: the policy learns that a few pixels of camera jitter do not change the
    action, which a few dozen demonstrations cannot teach by themselves.
    """
    if pad <= 0:
        return images
    b, _, h, w = images.shape
    padded = nn.functional.pad(images, (pad, pad, pad, pad), mode="replicate")
    dx = torch.randint(0, 2 * pad + 1, (b,), device=images.device)
    dy = torch.randint(0, 2 * pad + 1, (b,), device=images.device)
    rows = (dy[:, None] + torch.arange(h, device=images.device)[None, :])[:, None, :, None]
    cols = (dx[:, None] + torch.arange(w, device=images.device)[None, :])[:, None, None, :]
    batch = torch.arange(b, device=images.device)[:, None, None, None]
    chans = torch.arange(images.shape[1], device=images.device)[None, :, None, None]
    return padded[batch, chans, rows, cols]


def _module_key(feature_key: str) -> str:
    """A feature key as an ``nn.ModuleDict`` key (no dots allowed there)."""
    return feature_key.replace(".", "__")


def _mlp(in_dim: int, hidden: int, n_layers: int, out_dim: int, dropout: float) -> nn.Sequential:
    layers: list[nn.Module] = []
    dim = in_dim
    for _ in range(n_layers):
        layers += [nn.Linear(dim, hidden), nn.LayerNorm(hidden), nn.GELU()]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        dim = hidden
    layers.append(nn.Linear(dim, out_dim))
    return nn.Sequential(*layers)


class TemporalEnsembler:
    """Blends the overlapping action chunks predicted at successive steps.

    The action for step t is the average of every prediction made for t, weighted
    exp(-k * age): recent predictions (which saw the latest state) count most.
    """

    def __init__(self, coeff: float, chunk_size: int):
        self.decay = float(torch.exp(torch.tensor(-coeff)))
        self.chunk_size = chunk_size
        self.reset()

    def reset(self) -> None:
        self._sum: Tensor | None = None
        self._weight: Tensor | None = None

    def update(self, chunk: Tensor) -> Tensor:
        """Add ``chunk`` (B, H, A) predicted now; return the action (B, A) to execute now."""
        if self._sum is None or self._sum.shape != chunk.shape:
            self._sum = torch.zeros_like(chunk)
            self._weight = torch.zeros_like(chunk[..., :1])
        self._sum = self._sum * self.decay + chunk
        self._weight = self._weight * self.decay + 1.0
        action = self._sum[:, 0] / self._weight[:, 0]
        self._sum = _shift(self._sum)
        self._weight = _shift(self._weight)
        return action


def _shift(x: Tensor) -> Tensor:
    """Drop the first step of (B, H, ...) and append zeros: the window moves one step on."""
    return torch.cat([x[:, 1:], torch.zeros_like(x[:, :1])], dim=1)


class DexBCPolicy(PreTrainedPolicy):
    """Task-conditioned action-chunking MLP (see the module docstring)."""

    config_class = DexBCConfig
    name = "dexbc"

    def __init__(
        self,
        config: DexBCConfig,
        dataset_stats: dict[str, dict[str, Any]] | None = None,
        dataset_meta: Any | None = None,
        **kwargs: Any,
    ):
        super().__init__(config)
        config.validate_features()
        if config.torch_threads is not None:  # here, so that every entry point gets it
            torch.set_num_threads(config.torch_threads)
        self.config = config
        if dataset_meta is not None and config.task_embedding and not config.tasks:
            config.tasks = _dataset_tasks(dataset_meta)
        self.vocab = TaskVocabulary(config.tasks if config.task_embedding else [])
        self.n_tasks = len(self.vocab) if len(self.vocab) > 1 else 0  # one task: nothing to tell

        self.state_dim = config.input_features[OBS_STATE].shape[-1]
        env_ft = config.input_features.get(OBS_ENV_STATE)
        self.env_dim = env_ft.shape[-1] if env_ft is not None else 0
        self.action_dim = config.action_feature.shape[-1]
        self.image_keys = sorted(config.image_features)
        out_dim = config.chunk_size * self.action_dim
        if config.action_head == "modes":  # per mode: a chunk and a score
            out_dim = config.n_modes * (1 + out_dim)
        # Encoders exist only with cameras: a state-only model draws exactly the initial weights
        # (and, in training, the noise) it drew before cameras were supported.
        trunk_in = self.state_dim + self.env_dim + self.n_tasks
        if self.image_keys:
            encoders = {
                _module_key(key): ImageEncoder(
                    config.image_features[key].shape[0],
                    list(config.image_channels),
                    config.image_pooling,
                    config.image_coords,
                )
                for key in self.image_keys
            }
            trunk_in += sum(e.out_dim for e in encoders.values())
        self.net = _mlp(trunk_in, config.hidden_dim, config.n_layers, out_dim, config.dropout)
        if self.image_keys:
            self.image_encoders = nn.ModuleDict(encoders)

        low, high = _normalised_action_bounds(config, dataset_stats, self.action_dim)
        self.register_buffer("action_low", low)
        self.register_buffer("action_high", high)
        self.ensembler = (
            TemporalEnsembler(config.temporal_ensemble_coeff, config.chunk_size)
            if config.temporal_ensemble_coeff is not None
            else None
        )
        self._queue: deque[Tensor] = deque(maxlen=config.n_action_steps)

    # LeRobot policy API -----------------------------------------------------------------------

    def get_optim_params(self) -> dict:
        return self.parameters()

    def reset(self) -> None:
        self._queue.clear()
        if self.ensembler is not None:
            self.ensembler.reset()

    def forward(self, batch: dict[str, Any]) -> tuple[Tensor, dict]:
        """Masked L1 (or MSE) between the predicted and demonstrated normalised action chunks;
        with several modes, that of the nearest mode (the winner) plus its score's loss."""
        target = batch[ACTION]
        if target.dim() == 2:  # chunk_size == 1 datasets may come without the time axis
            target = target.unsqueeze(1)
        valid = torch.ones(target.shape[:2], dtype=target.dtype, device=target.device)
        if "action_is_pad" in batch:
            valid = (~batch["action_is_pad"]).to(target.dtype)
        if self.config.action_head == "modes":
            return self._modes_loss(batch, target, valid)
        err = self._error(self._predict(batch, noise=self.training), target)
        loss = (err.mean(-1) * valid).sum() / valid.sum().clamp(min=1.0)
        return loss, {f"{self.config.loss}_loss": float(loss.detach())}

    def _modes_loss(
        self, batch: dict[str, Any], target: Tensor, valid: Tensor
    ) -> tuple[Tensor, dict]:
        scores, chunks = self._modes(batch, noise=self.training)
        err = self._chunk_error(chunks, target[:, None], valid[:, None])  # (B, K)
        winner = err.detach().argmin(-1)
        k = self.config.n_modes
        share = torch.full_like(err, _LOSER_SHARE / max(k - 1, 1))  # every mode keeps learning
        share.scatter_(1, winner[:, None], 1.0 - _LOSER_SHARE if k > 1 else 1.0)
        fit = (share * err).sum(-1).mean()
        pick = F.cross_entropy(scores, winner)
        loss = fit + self.config.mode_score_weight * pick
        fit, pick = float(fit.detach()), float(pick.detach())
        return loss, {f"{self.config.loss}_loss": fit, "mode_ce": pick}

    def _error(self, pred: Tensor, target: Tensor) -> Tensor:
        """Element-wise L1 or squared error, as ``config.loss`` says."""
        return (pred - target).abs() if self.config.loss == "l1" else (pred - target) ** 2

    def _chunk_error(self, pred: Tensor, target: Tensor, valid: Tensor) -> Tensor:
        """Per sample (and mode) mean error over the valid steps of the chunk."""
        err = self._error(pred, target)
        steps = valid.expand(err.shape[:-1])
        return (err.mean(-1) * steps).sum(-1) / steps.sum(-1).clamp(min=1.0)

    def _modes(self, batch: dict[str, Any], noise: bool = False) -> tuple[Tensor, Tensor]:
        """Mode scores (B, K) and chunks (B, K, H, A)."""
        k, h, a = self.config.n_modes, self.config.chunk_size, self.action_dim
        out = self.net(self._features(batch, noise))
        return out[:, :k], out[:, k:].reshape(-1, k, h, a)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Any], **kwargs: Any) -> Tensor:
        if self.config.action_head == "modes":  # the best-scored mode: deterministic
            scores, chunks = self._modes(batch)
            chunk = chunks[torch.arange(chunks.shape[0]), scores.argmax(-1)]
        else:
            chunk = self._predict(batch)
        chunk = torch.maximum(torch.minimum(chunk, self.action_high), self.action_low)
        if not torch.isfinite(chunk).all():
            raise RuntimeError("dexbc predicted a non-finite action; refusing to emit it")
        return chunk

    @torch.no_grad()
    def select_action(self, batch: dict[str, Any], **kwargs: Any) -> Tensor:
        self.eval()
        if self.ensembler is not None:
            return self.ensembler.update(self.predict_action_chunk(batch))
        if not self._queue:
            chunk = self.predict_action_chunk(batch)[:, : self.config.n_action_steps]
            self._queue.extend(chunk.transpose(0, 1))
        return self._queue.popleft()

    # internals ----------------------------------------------------------------------------------

    def _features(self, batch: dict[str, Any], noise: bool = False) -> Tensor:
        state = batch[OBS_STATE]
        if state.dim() == 3:  # (B, n_obs_steps=1, D)
            state = state[:, -1]
        parts = [state]
        if self.env_dim:
            env = batch[OBS_ENV_STATE]
            parts.append(env[:, -1] if env.dim() == 3 else env)
        x = torch.cat(parts, dim=-1).float().clamp(-self.config.input_clip, self.config.input_clip)
        if noise and self.config.input_noise_std > 0:  # training only: inference is exact
            x = x + torch.randn_like(x) * self.config.input_noise_std
        if self.image_keys:
            x = torch.cat([x, *self._image_features(batch, augment=noise)], dim=-1)
        if self.n_tasks:
            x = torch.cat([x, self._task_one_hot(batch, x.shape[0], x.device)], dim=-1)
        return x

    def _image_features(self, batch: dict[str, Any], augment: bool) -> list[Tensor]:
        feats = []
        for key in self.image_keys:
            if key not in batch:
                raise KeyError(
                    f"dexbc was trained with the camera {key!r}, which the batch lacks (it has "
                    f"{sorted(k for k in batch if k.startswith('observation.'))}); in the dexhand "
                    "env render it with --env.obs_type=pixels_agent_pos"
                )
            image = batch[key]
            if image.dim() == 5:  # (B, n_obs_steps=1, C, H, W)
                image = image[:, -1]
            clip = self.config.input_clip
            image = image.float().clamp(-clip, clip)
            if self.config.image_downsample > 1:  # coarser input: a few x fewer multiply-adds
                image = F.avg_pool2d(image, self.config.image_downsample, ceil_mode=True)
            if augment:  # training only
                image = random_shift(image, self.config.image_shift_pad)
            feats.append(self.image_encoders[_module_key(key)](image))
        return feats

    def _task_one_hot(self, batch: dict[str, Any], n: int, device: torch.device) -> Tensor:
        tasks = batch.get("task")
        if tasks is None:
            raise ValueError(
                f"dexbc was trained on several tasks {self.vocab.tasks}; the batch has no 'task'"
            )
        if isinstance(tasks, str):
            tasks = [tasks] * n
        if len(tasks) != n:
            raise ValueError(f"dexbc: {len(tasks)} task texts for a batch of {n}")
        idx = torch.tensor([self.vocab.index(t) for t in tasks], device=device)
        return nn.functional.one_hot(idx, self.n_tasks).float()

    def _predict(self, batch: dict[str, Any], noise: bool = False) -> Tensor:
        out = self.net(self._features(batch, noise))
        return out.view(-1, self.config.chunk_size, self.action_dim)


def _dataset_tasks(dataset_meta: Any) -> list[str]:
    """Task texts of a LeRobotDatasetMetadata, in task-index order."""
    tasks = getattr(dataset_meta, "tasks", None)
    if tasks is None or len(tasks) == 0:
        return []
    if hasattr(tasks, "sort_values"):  # pandas DataFrame indexed by task text (v3)
        return [str(t) for t in tasks.sort_values("task_index").index]
    if isinstance(tasks, dict):  # {task_index: text}
        return [str(tasks[k]) for k in sorted(tasks)]
    return [str(t) for t in tasks]


def _normalised_action_bounds(
    config: DexBCConfig, stats: dict[str, dict[str, Any]] | None, dim: int
) -> tuple[Tensor, Tensor]:
    """The demonstrated action range (+margin) in the normaliser's units; +-inf without stats.

    Loaded checkpoints overwrite these buffers with the values computed at training time.
    """
    inf = torch.full((dim,), float("inf"))
    if not stats or ACTION not in stats:
        return -inf, inf
    st = floor_stats(stats, [ACTION], config.std_floor_ratio)[ACTION]
    needed = {"min", "max", "mean", "std"}
    if not needed <= set(st):
        return -inf, inf
    t = {k: torch.as_tensor(st[k], dtype=torch.float32).reshape(-1) for k in needed}
    margin = _ACTION_MARGIN * (t["max"] - t["min"])
    lo, hi = t["min"] - margin, t["max"] + margin
    mode = config.normalization_mapping.get("ACTION")
    if mode is not None and mode.value == "MEAN_STD":
        return (lo - t["mean"]) / (t["std"] + _NORM_EPS), (hi - t["mean"]) / (t["std"] + _NORM_EPS)
    if mode is not None and mode.value == "MIN_MAX":
        span = t["max"] - t["min"]
        return 2 * (lo - t["min"]) / span - 1, 2 * (hi - t["min"]) / span - 1
    if mode is not None and mode.value == "IDENTITY":
        return lo, hi
    return -inf, inf  # quantile modes: no cheap closed form, no clamp
