"""Helpers of the pipeline tests: lerobot's scripts run in-process, exactly as their CLIs do."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from typing import Any

import pytest


def require_lerobot_datasets() -> None:
    """Skip (with the reason) where lerobot's ``dataset`` extra is not installed."""
    try:
        import lerobot.datasets  # noqa: F401
    except ImportError as err:
        pytest.skip(f"lerobot[dataset] is not installed: {err}", allow_module_level=True)


def run_native(script: str, args: list[str]) -> Any:
    """``lerobot-<script> ARGS`` in this process: the console script's own ``main()``.

    ``main()`` runs lerobot's plugin discovery, so this also checks that the installed
    ``lerobot_robot_dexhand`` distribution registers the project's types.
    """
    module = importlib.import_module(f"lerobot.scripts.lerobot_{script.replace('-', '_')}")
    saved = sys.argv
    sys.argv = [f"lerobot-{script}", *args]
    try:
        return module.main()
    finally:
        sys.argv = saved


def record_args(root: Path, task: str, episodes: int, seconds: float, **extra: Any) -> list[str]:
    """lerobot-record arguments for a short synthetic-teleop recording on dexhand_sim."""
    options = {
        "robot.type": "dexhand_sim",
        "teleop.type": "dexhand_gesture",
        "teleop.source": "synthetic",
        "dataset.repo_id": f"local/{root.name}",
        "dataset.root": str(root),
        "dataset.single_task": task,
        "dataset.num_episodes": episodes,
        "dataset.episode_time_s": seconds,
        "dataset.reset_time_s": 0,
        "dataset.fps": 30,
        "dataset.push_to_hub": "false",
        "dataset.no_stamp": "true",
        "play_sounds": "false",
    }
    options.update(extra)
    return [f"--{k}={v}" for k, v in options.items()]
