"""dexhand keep-successful: a copy of a dataset with only its successful episodes, by LeRobot.

An episode succeeded when any of its frames has ``next.success`` (what ``dexhand_sim``
records in an object task, :mod:`dexhand.robots.sim.outcome`, and what the operator's key
marks on the real hand). The others are removed by ``lerobot-edit-dataset --operation.type
delete_episodes`` into ``--output`` (the source is left as it is); the kept episodes are
renumbered 0.. in their order. A dataset without the feature is refused by name: nothing
says how its episodes ended.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np

from dexhand.errors import DexHandUserError
from dexhand.lerobot_ext.cli import add_command
from dexhand.lerobot_ext.commands.pipeline_common import cli_value, resolve_dataset, run_lerobot
from dexhand.robots.sim.outcome import SUCCESS


def episode_outcomes(root: Path) -> dict[int, bool]:
    """Each episode's outcome: True when any of its frames succeeded."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(f"local/{Path(root).name}", root=root)
    if SUCCESS not in ds.meta.features:
        raise DexHandUserError(
            f"{root} has no {SUCCESS!r} feature: its episodes' outcomes were not recorded "
            "(dexhand_sim records them in an object task, --robot.task)"
        )
    columns = ds.hf_dataset.select_columns(["episode_index", SUCCESS]).with_format("numpy")
    episode = np.asarray(columns["episode_index"])
    success = np.asarray(columns[SUCCESS]).reshape(len(episode), -1).any(axis=1)
    return {int(e): bool(success[episode == e].any()) for e in np.unique(episode)}


def keep_successful(dataset: str | Path, output: str | Path, overwrite: bool = False) -> dict:
    """Write ``output``: ``dataset`` without its failed episodes. Returns the kept and the
    removed episode indices (the source's)."""
    _, root = resolve_dataset(dataset)
    _, out = resolve_dataset(output)
    if out.resolve() == root.resolve():
        raise DexHandUserError("--output must be another folder than --dataset")
    outcomes = episode_outcomes(root)
    kept = [e for e, ok in outcomes.items() if ok]
    removed = [e for e, ok in outcomes.items() if not ok]
    if not kept:
        raise DexHandUserError(f"{root}: none of its {len(outcomes)} episodes succeeded")
    if out.exists():
        if not overwrite:
            raise FileExistsError(f"{out} exists: pass --overwrite to replace it")
        shutil.rmtree(out)
    if removed:
        run_lerobot("edit-dataset", [
            f"--repo_id=local/{root.name}", f"--root={root}",
            "--operation.type=delete_episodes",
            f"--operation.episode_indices={cli_value(removed)}",
            f"--new_repo_id=local/{out.name}", f"--new_root={out}",
        ])  # fmt: skip
    else:  # lerobot refuses an empty deletion: every episode is kept as it is
        shutil.copytree(root, out, ignore=shutil.ignore_patterns("cache"))
    return {"output": out, "kept": kept, "removed": removed}


def register(sub: argparse._SubParsersAction) -> None:
    parser = add_command(sub, "keep-successful", __doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="source dataset name or path")
    parser.add_argument("--output", required=True, help="the new dataset's name or path")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    result = keep_successful(args.dataset, args.output, overwrite=args.overwrite)
    n_kept, n_removed = len(result["kept"]), len(result["removed"])
    print(
        f"wrote {result['output']}: kept {n_kept} of {n_kept + n_removed} episodes "
        f"(removed, failed: {result['removed'] or 'none'})"
    )
    return 0
