"""``dexhand eval``: lerobot-eval of a trained policy in the simulated task suite (``dexhand``).

Runs lerobot's evaluation unchanged (``--env.type=dexhand``, one suite per task, vectorised
envs in this process) and prints the per-task success table from its ``eval_info.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from dexhand import lerobot_compat as compat
from dexhand.errors import OptionError, require_at_least
from dexhand.lerobot_ext.cli import add_command
from dexhand.lerobot_ext.commands.pipeline_common import (
    OUTPUTS_ROOT,
    add_passthrough,
    lerobot_args,
    options_from,
    run_lerobot,
    torch_threads,
)
from dexhand.tasks import PINCH_TASK_NAMES, TASK_DESCRIPTIONS, TASKS


def register(sub: argparse._SubParsersAction) -> None:
    parser = add_command(sub, "eval", __doc__.splitlines()[0])
    parser.add_argument(
        "--policy", required=True, type=Path, help="trained policy folder (pretrained_model)"
    )
    parser.add_argument(
        "--tasks",
        default=None,
        help="comma-separated dexhand env tasks (default: the tasks the policy was trained on)",
    )
    parser.add_argument("--episodes", type=int, default=20, help="episodes per task")
    parser.add_argument("--batch-size", type=int, default=10, help="envs stepped together")
    parser.add_argument("--videos", type=int, default=1, help="rollout videos kept per task")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--output", type=Path, default=None, help="default outputs/eval/<name>")
    add_passthrough(parser, "eval")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.tasks is None:
        tasks = policy_tasks(args.policy) or list(PINCH_TASK_NAMES)
        print(f"evaluating on {', '.join(tasks)} (the policy's training tasks; --tasks to choose)")
    else:
        tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    result = evaluate(**options_from(args, evaluate, tasks=tasks))
    print(format_table(result["tasks"]))
    print(f"details: {result['eval_info']}")
    return 0


def eval_args(
    policy: Path,
    tasks: list[str],
    episodes: int,
    batch_size: int,
    output: Path,
    seed: int = 1000,
    extra: list[str] | None = None,
) -> list[str]:
    require_at_least("--episodes", episodes, 1)
    require_at_least("--batch-size", batch_size, 1)
    if not tasks:
        raise SystemExit("--tasks is empty")
    unknown = [t for t in tasks if t not in TASKS]
    if unknown:
        raise OptionError(f"--tasks: unknown task(s) {unknown}; the tasks are {list(TASKS)}")
    if not (Path(policy) / "config.json").is_file():
        raise SystemExit(f"{policy} is not a trained policy folder (no config.json)")
    options: dict[str, Any] = {
        "policy.path": policy,
        "policy.device": "cpu",
        "env.type": "dexhand",
        "env.task": ",".join(tasks),
        "eval.n_episodes": episodes,
        "eval.batch_size": max(1, min(batch_size, episodes)),
        "eval.use_async_envs": False,
        "output_dir": output,
        "seed": seed,
    }
    cameras = policy_cameras(policy)
    if len(cameras) > 1:
        raise OptionError(
            f"{policy} takes {len(cameras)} cameras {cameras}; the dexhand env renders one"
        )
    if cameras:  # a policy that sees gets the env's rendering of the camera it was trained on
        options["env.obs_type"] = "pixels_agent_pos"
        options["env.camera"] = cameras[0].removeprefix("observation.images.")
    return lerobot_args(options, extra)


def policy_tasks(policy: Path) -> list[str]:
    """The registry tasks a trained policy was trained on, from the task texts it saved (dexbc)
    or its training dataset's ``meta/tasks.parquet``; [] when neither says."""
    policy = Path(policy)
    config_file = policy / "config.json"
    if not config_file.is_file():
        return []
    texts = list(json.loads(config_file.read_text()).get("tasks") or [])
    train_config = policy / "train_config.json"
    if not texts and train_config.is_file():
        root = (json.loads(train_config.read_text()).get("dataset") or {}).get("root")
        tasks_file = Path(root or "") / "meta" / "tasks.parquet"
        if root and tasks_file.is_file():
            import pandas as pd

            texts = list(pd.read_parquet(tasks_file).index)
    by_text = {text: name for name, text in TASK_DESCRIPTIONS.items()}
    return [by_text[t] for t in texts if t in by_text]


def policy_cameras(policy: Path) -> list[str]:
    """The camera features (``observation.images.*``) a trained policy takes as input."""
    config = json.loads((Path(policy) / "config.json").read_text())
    return [k for k in config.get("input_features") or {} if k.startswith("observation.images.")]


def evaluate(
    policy: Path,
    tasks: list[str] | tuple[str, ...] = PINCH_TASK_NAMES,
    episodes: int = 20,
    batch_size: int = 10,
    videos: int = 1,
    seed: int = 1000,
    output: Path | None = None,
    extra: list[str] | None = None,
) -> dict[str, Any]:
    """Run lerobot-eval; returns ``{"tasks": {task: {success_rate, episodes}}, ...}``."""
    require_at_least("--videos", videos, 0)
    policy = Path(policy)
    output = Path(output) if output else OUTPUTS_ROOT / "eval" / policy.parent.parent.parent.name
    args = eval_args(policy, list(tasks), episodes, batch_size, output, seed, extra)
    # dexbc is a tiny MLP: one thread avoids oversubscribing the cores.
    threads = 1 if json.loads((policy / "config.json").read_text()).get("type") == "dexbc" else None
    with torch_threads(threads), compat.rendered_episodes(videos):
        run_lerobot("eval", args)
    info_path = output / "eval_info.json"
    info = json.loads(info_path.read_text())
    table = success_table(info)
    return {"tasks": table, "eval_info": str(info_path), "videos": _videos(info)}


def success_table(info: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per task: success rate (0..1) and episode count, from lerobot's ``eval_info.json``."""
    table: dict[str, dict[str, Any]] = {}
    for task, group in info.get("per_group", {}).items():
        table[task] = {
            "success_rate": float(group["pc_success"]) / 100.0,
            "episodes": int(group["n_episodes"]),
        }
    return table


def _videos(info: dict[str, Any]) -> dict[str, list[str]]:
    return {t: list(g.get("video_paths", [])) for t, g in info.get("per_group", {}).items()}


def format_table(table: dict[str, dict[str, Any]]) -> str:
    lines = ["| task | success | episodes |", "|---|---|---|"]
    for task, row in table.items():
        lines.append(f"| {task} | {100 * row['success_rate']:.0f} % | {row['episodes']} |")
    return "\n".join(lines)
