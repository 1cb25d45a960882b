"""Pre/post-processing of ``dexbc``: LeRobot's standard steps with floored normalisation stats.

Pipeline (as for LeRobot's own ACT/VQ-BeT): rename -> add batch dim -> device -> normalise, and
unnormalise -> cpu. The one difference is :func:`floor_stats`: a joint that barely moved in the
demonstrations has a std near 0, and dividing by it turns sensor noise into huge inputs.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from lerobot.processor import (
    PolicyAction,
    PolicyProcessorPipeline,
    make_default_pre_post_processors,
)

from .configuration_dexbc import DexBCConfig


def floor_stats(
    stats: dict[str, dict[str, Any]] | None, keys: list[str], ratio: float
) -> dict[str, dict[str, Any]] | None:
    """A copy of ``stats`` whose ``std`` of each key in ``keys`` is at least ``ratio * max(std)``.

    The floor is relative per feature (degrees for joints, whatever unit the env state has) and
    never below 1e-6. ``min``/``max`` are widened to keep ``max - min`` above the same floor.
    """
    if stats is None:
        return None
    out = {key: dict(value) for key, value in stats.items()}
    for key in keys:
        if key not in out or "std" not in out[key]:
            continue
        std = np.asarray(_to_numpy(out[key]["std"]), dtype=np.float64)
        floor = max(float(np.max(std)) * ratio if std.size else 0.0, 1e-6)
        out[key]["std"] = _like(out[key]["std"], np.maximum(std, floor))
        if "min" in out[key] and "max" in out[key]:
            lo = np.asarray(_to_numpy(out[key]["min"]), dtype=np.float64)
            hi = np.asarray(_to_numpy(out[key]["max"]), dtype=np.float64)
            pad = np.maximum(floor - (hi - lo), 0.0) / 2
            out[key]["min"] = _like(out[key]["min"], lo - pad)
            out[key]["max"] = _like(out[key]["max"], hi + pad)
    return out


def _to_numpy(value: Any) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    return np.asarray(value)


def _like(template: Any, value: np.ndarray) -> Any:
    """``value`` in the container type of ``template`` (tensor or array), same dtype."""
    if isinstance(template, torch.Tensor):
        return torch.as_tensor(value, dtype=template.dtype)
    return value.astype(np.asarray(template).dtype)


def make_dexbc_pre_post_processors(
    config: DexBCConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """LeRobot's default policy pipelines, fed with :func:`floor_stats`-ed dataset stats."""
    keys = [*(config.input_features or {}), *(config.output_features or {})]
    stats = floor_stats(dataset_stats, keys, config.std_floor_ratio)
    return make_default_pre_post_processors(config, stats)
