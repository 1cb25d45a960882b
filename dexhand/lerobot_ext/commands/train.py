"""``dexhand train``: lerobot-train with the project's presets and local, offline defaults."""

from __future__ import annotations

import argparse
import contextlib
import shutil
from pathlib import Path
from typing import Any

from dexhand import lerobot_compat as compat
from dexhand.errors import OptionError, require_at_least
from dexhand.lerobot_ext import heap
from dexhand.lerobot_ext.cli import add_command
from dexhand.lerobot_ext.commands.pipeline_common import (
    OUTPUTS_ROOT,
    add_passthrough,
    dataset_exists,
    episode_count,
    lerobot_args,
    load_preset,
    options_from,
    resolve_dataset,
    run_lerobot,
    torch_threads,
)

PRETRAINED = Path("checkpoints") / "last" / "pretrained_model"


def register(sub: argparse._SubParsersAction) -> None:
    parser = add_command(
        sub, "train", "Train a policy on a local dataset with lerobot-train (nothing is pushed)."
    )
    parser.add_argument("--dataset", required=True, help="dataset name under datasets/ or a path")
    parser.add_argument(
        "--preset",
        default="dexbc",
        help="configs/train/<preset>.yaml (dexbc, act, diffusion) or a YAML file",
    )
    parser.add_argument("--steps", type=int, default=None, help="training steps (preset's)")
    parser.add_argument("--batch-size", type=int, default=None)
    parser.add_argument(
        "--output", type=Path, default=None, help="run folder (outputs/train/<dataset>_<policy>)"
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads (default: 1 for dexbc, whose tiny MLP is fastest on one)",
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--resume", action="store_true", help="continue the run in --output")
    group.add_argument("--overwrite", action="store_true", help="delete --output first")
    parser.add_argument(
        "--no-frame-cache", dest="frame_cache_on", action="store_false",
        help="decode camera frames every sample, as lerobot does (default: decoded once into "
        "<dataset>/cache, see lerobot_ext/frame_cache.py)",
    )  # fmt: skip
    add_passthrough(parser, "train")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    policy = train(**options_from(args, train, train_args))
    print(f"policy: {policy}")
    return 0


def default_output(dataset_root: Path, policy_type: str) -> Path:
    return OUTPUTS_ROOT / "train" / f"{dataset_root.name}_{policy_type}"


def train_args(
    dataset: str | Path,
    preset: str | Path = "dexbc",
    steps: int | None = None,
    batch_size: int | None = None,
    output: Path | None = None,
    resume: bool = False,
    extra: list[str] | None = None,
) -> tuple[list[str], Path]:
    """The lerobot-train arguments for a run, and its output folder."""
    require_at_least("--steps", steps, 1)
    require_at_least("--batch-size", batch_size, 1)
    repo_id, root = resolve_dataset(dataset)
    if not dataset_exists(root):
        raise SystemExit(f"no LeRobot dataset at {root} (record one with `dexhand record`)")
    if episode_count(root) == 0:  # lerobot would then look for it on the hub
        raise SystemExit(
            f"the dataset at {root} holds no episode (a recording that saved none): record "
            "episodes into it with `dexhand record`"
        )
    options: dict[str, Any] = dict(load_preset("train", preset))
    policy_type = str(options.get("policy.type", "dexbc"))
    output = Path(output) if output is not None else default_output(root, policy_type)
    options.update({"dataset.repo_id": repo_id, "dataset.root": root, "output_dir": output})
    if steps is not None:
        options["steps"] = steps
    if batch_size is not None:
        options["batch_size"] = batch_size
    total = int(options.get("steps") or 0)
    if total and "log_freq" in options:  # a short run still shows its loss: ten lines at most
        options["log_freq"] = max(1, min(int(options["log_freq"]), total // 10))
    if resume:
        config = output / PRETRAINED / "train_config.json"
        if not config.is_file():
            raise SystemExit(f"--resume: no checkpoint at {config}")
        options = {"config_path": config, "resume": True, **{
            k: v for k, v in options.items() if k in ("steps", "output_dir")
        }}  # fmt: skip
    args = lerobot_args(options, extra)
    check_counts(args)
    return args, output


def check_counts(args: list[str]) -> None:
    """The counts as lerobot-train gets them (a preset's, or passed through after ``--``):
    ``--steps=0`` is a ZeroDivisionError in lerobot's learning-rate schedule."""
    for arg in args:
        key, _, value = arg.partition("=")
        if key in ("--steps", "--batch_size"):
            try:
                number = int(value)
            except ValueError:
                continue  # draccus names a value that does not parse
            require_at_least(key, number, 1)


def check_output_folder(output: Path) -> None:
    """Fail before training, not at the first checkpoint, when ``output`` cannot be made."""
    try:
        output.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OptionError(
            f"--output {output}: cannot create its folder ({err.strerror}: {err.filename}); "
            "give a writable path"
        ) from None
    if output.exists() and not output.is_dir():
        raise OptionError(f"--output {output} is a file: give a folder path")


def train(
    dataset: str | Path,
    preset: str | Path = "dexbc",
    *,
    overwrite: bool = False,
    threads: int | None = None,
    frame_cache_on: bool = True,
    **options: Any,
) -> Path:
    """Run lerobot-train (``options``: :func:`train_args`'s); returns the policy folder.

    The policy folder is ``<output>/checkpoints/last/pretrained_model``.
    """
    require_at_least("--threads", threads, 1)
    args, output = train_args(dataset, preset, **options)
    check_output_folder(output)
    if output.exists() and not options.get("resume", False):
        if not overwrite:
            raise SystemExit(f"{output} exists: pass --resume to continue or --overwrite")
        shutil.rmtree(output)
    if threads is not None and "--policy.type=dexbc" in args:
        args.append(f"--policy.torch_threads={threads}")  # the policy sets its threads (1)
    from dexhand.lerobot_ext import frame_cache  # torch: imported when a run trains, not for --help

    cache = frame_cache.enabled() if frame_cache_on else contextlib.nullcontext()
    heap.keep_freed_blocks()  # a step's large tensors reuse freed memory (lerobot_ext/heap.py)
    with torch_threads(threads), cache, compat.checkpoint_on_interrupt() as state:
        try:
            run_lerobot("train", args)
        except KeyboardInterrupt:
            if state["interrupted"] and (output / PRETRAINED).is_dir():
                print(f"interrupted: checkpoint saved, `--resume` continues from {output}")
            raise
    return output / PRETRAINED
