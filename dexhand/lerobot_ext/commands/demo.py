"""``dexhand demo``: the README's main job on embedded defaults (no hardware, no network).

1. the paper's kinematic analysis, printed as a table;
2. a synthetic human hand (a different seeded hand per episode) performs each pinch; the
   gesture teleoperator retargets it and drives ``dexhand_sim``; ``lerobot-record`` writes the
   episodes into ``datasets/demo_pinch`` (the human keypoints go beside it, one file per
   episode, frame-aligned, in ``human_keypoints/``);
3. ``lerobot-train`` trains the ``dexbc`` policy on it;
4. ``lerobot-eval`` runs it in the ``dexhand`` env, 20 episodes per pinch task, and a short
   rendered rollout;
5. ``lerobot-replay`` replays one recorded episode on ``dexhand_sim`` (tracking error);
6. an object task (``grasp_hold``: a new object on the palm each episode): demonstrations by the
   scripted-expert teleoperator through ``lerobot-record``, with the palm camera; ``dexbc``
   trained on images + joint state; evaluated beside the scripted expert and the blind
   baseline; a rollout video (the ``demo`` preset of :mod:`dexhand.lerobot_ext.learning`);
7. plots, the success table and ``outputs/demo/summary.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from dexhand.lerobot_ext.commands.pipeline_common import (
    episode_count,
    logged,
    offline_defaults,
    resolve_dataset,
)
from dexhand.robots.analysis.report import write_reports
from dexhand.robots.analysis.workspace import WorkspaceParams, analysis_chains, analyze
from dexhand.robots.model.hand_config import load_hand_config
from dexhand.tasks import FPS
from dexhand.tasks import PINCH_TASK_NAMES as PINCH_TASKS

VIDEO_TASK = PINCH_TASKS[0]  # the task of the rendered rollout
# The synthetic human: a short open hand, then the pinch, held to the end of the episode.
OPEN_S, TRANSITION_S, PINCH_HOLDS = 0.1, 0.7, 4  # 99 frames: longer than an episode
EPISODE_S = 3.0


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("demo", help="the embedded end-to-end demo")
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"))
    parser.add_argument("--dataset", default="demo_pinch", help="dataset name under datasets/")
    parser.add_argument("--samples", type=int, default=1_000_000, help="analysis samples")
    parser.add_argument("--episodes", type=int, default=10, help="recorded episodes per task")
    parser.add_argument("--steps", type=int, default=500, help="dexbc training steps")
    parser.add_argument("--eval-episodes", type=int, default=20, help="eval episodes per task")
    parser.add_argument("--skip-analysis", action="store_true")
    parser.add_argument("--skip-object", action="store_true", help="no object-task stage")
    parser.add_argument(
        "--object-preset", default="demo", help="learning preset of the object stage (demo, smoke)"
    )
    parser.add_argument(
        "--reuse-dataset", action="store_true", help="keep an existing demo dataset"
    )
    parser.set_defaults(func=run)


def run_analysis(out: Path, samples: int) -> str:
    """Run the kinematic analysis into ``out/analysis`` and return its Markdown table."""
    config = load_hand_config()
    params = WorkspaceParams(samples=samples, seed=0)
    total = samples * len(analysis_chains(config))
    with tqdm(total=total, unit="sample", unit_scale=True, desc="kinematic analysis") as bar:
        results = analyze(config, params, progress=bar.update)
    write_reports(config, results, params, out / "analysis", plots=True)
    return (out / "analysis" / "workspace.md").read_text()


# -- helpers ---------------------------------------------------------------------------------


def say(text: str) -> None:
    """Progress for the person watching (the real terminal, even while logs are redirected)."""
    print(text, file=sys.__stdout__, flush=True)


def human_keypoints(task: str, seed: int) -> np.ndarray:
    """(T, 21, 3) keypoints of one synthetic human (``seed``): open hand -> ``task``, held."""
    from dexhand.people.synthetic_hand import SyntheticHand

    hand = SyntheticHand(seed=seed)
    seq = hand.sequence(
        ["open"] + [task] * PINCH_HOLDS,
        fps=FPS,
        hold_s=OPEN_S,
        transition_s=TRANSITION_S,
        camera="random",
        motion=0.3,
        noise_m=0.001,
    )
    return seq.keypoints.astype(np.float32)


# -- stages ----------------------------------------------------------------------------------


def record_demos(root: Path, episodes: int, out: Path) -> dict[str, Any]:
    """One lerobot-record run per episode (each a fresh synthetic human), appended."""
    from dexhand.lerobot_ext.commands.record import record

    kp_dir = out / "keypoints"
    kp_dir.mkdir(parents=True, exist_ok=True)
    side = root / "human_keypoints"
    start = time.perf_counter()
    jobs = [(task, i) for task in PINCH_TASKS for i in range(episodes)]
    for task, i in tqdm(jobs, desc="recording", unit="episode", file=sys.__stdout__):
        seed = 1000 * (PINCH_TASKS.index(task) + 1) + i
        kp = human_keypoints(task, seed)
        kp_file = kp_dir / f"{task}_{i:03d}.npy"
        np.save(kp_file, kp)
        before = episode_count(root)
        with logged(out / "logs" / "record.log"):
            record(
                root,
                task,
                episodes=1,
                episode_s=EPISODE_S,
                reset_s=0,
                fps=FPS,
                source=f"keypoints:{kp_file}",
                extra=["--dataset.video=false"],
            )
            frames = _episode_frames(root, before)
        side.mkdir(exist_ok=True)
        np.save(side / f"episode_{before:06d}.npy", kp[:frames])
    return {"episodes": episode_count(root), "seconds": time.perf_counter() - start}


def _episode_frames(root: Path, episode: int) -> int:
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata(f"local/{root.name}", root=root)
    lengths = dict(zip(meta.episodes["episode_index"], meta.episodes["length"], strict=True))
    return int(lengths[episode])


def evaluate_policy(policy: Path, out: Path, episodes: int) -> dict[str, Any]:
    from dexhand.lerobot_ext.commands.evaluate import evaluate

    with logged(out / "logs" / "eval.log"):
        result = evaluate(
            policy, PINCH_TASKS, episodes=episodes, batch_size=10, videos=0, output=out / "eval"
        )
        video = evaluate(  # 3 s that show the pinch being made and held
            policy,
            (VIDEO_TASK,),
            episodes=1,
            batch_size=1,
            videos=1,
            output=out / "video",
            extra=["--env.terminate_on_success=false", "--env.episode_length=90"],
        )
    clips = [p for paths in video["videos"].values() for p in paths]
    if clips:
        shutil.copy(clips[0], out / f"rollout_{VIDEO_TASK}.mp4")
    result["video"] = str(out / f"rollout_{VIDEO_TASK}.mp4") if clips else None
    return result


def replay_one(root: Path, out: Path) -> dict[str, Any]:
    from dexhand.lerobot_ext.commands.replay import replay

    with logged(out / "logs" / "replay.log"):
        return replay(root, episode=0, report=out / "replay_episode0_sim.json")


def plot_results(root: Path, table: dict[str, Any], out: Path) -> list[str]:
    """Success per task, and the recorded commands of one episode per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    paths = []
    fig, ax = plt.subplots(figsize=(5, 3.2))
    tasks = list(table)
    rates = [100 * table[t]["success_rate"] for t in tasks]
    ax.bar(tasks, rates, color="tab:green")
    ax.axhline(90, color="k", ls="--", lw=1, label="90 % target")
    ax.set_ylim(0, 105)
    ax.set_ylabel("success (%)")
    ax.set_title("dexbc in the dexhand sim env")
    ax.legend(loc="lower right")
    for i, (r, t) in enumerate(zip(rates, tasks, strict=True)):
        ax.text(i, r + 1, f"{r:.0f}% (n={table[t]['episodes']})", ha="center", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "success.png", dpi=120)
    plt.close(fig)
    paths.append(str(out / "success.png"))

    ds = LeRobotDataset(f"local/{root.name}", root=root)
    names = ds.features["action"]["names"]
    ep = np.asarray(ds.hf_dataset["episode_index"])
    act = np.stack([np.asarray(a) for a in ds.hf_dataset["action"]])
    tasks_of = dict(zip(ds.meta.episodes["episode_index"], ds.meta.episodes["tasks"], strict=True))
    fig, axes = plt.subplots(1, 3, figsize=(13.5, 3.6), sharey=True)
    for ax, task in zip(axes, PINCH_TASKS, strict=True):
        eps = [e for e, t in tasks_of.items() if any(task.split("_")[1] in x for x in t)]
        if not eps:
            continue
        a = act[ep == eps[0]]
        t = np.arange(len(a)) / ds.fps
        for j, name in enumerate(names):  # colour = chain, line style = joint within it
            style = ("-", "--", ":", "-.")[j % 4]
            ax.plot(t, a[:, j], lw=1, ls=style, color=f"C{j // 4}", label=name.removesuffix(".pos"))
        ax.set_title(f"{task}: episode {eps[0]} commands")
        ax.set_xlabel("time (s)")
    axes[0].set_ylabel("joint command (deg)")
    axes[-1].legend(fontsize=6, loc="center left", bbox_to_anchor=(1.02, 0.5), ncol=1)
    fig.tight_layout()
    fig.savefig(out / "demo_commands.png", dpi=120)
    plt.close(fig)
    paths.append(str(out / "demo_commands.png"))
    return paths


def object_task(out: Path, preset_name: str = "demo") -> dict[str, dict[str, Any]]:
    """The object-task stage: a learning preset (``demo``), then a rollout video per task."""
    from dexhand.lerobot_ext.learning.benchmark import rollout_video, run_benchmark
    from dexhand.lerobot_ext.learning.presets import get_preset

    preset = get_preset(preset_name)
    result = run_benchmark(preset, out, lambda text: say("      " + text))
    rows = {}
    for task, row in result["tasks"].items():
        policy = out / "train" / f"dexbc_{task}_{preset.teleop}" / "checkpoints" / "last"
        rows[task] = {
            "row": {
                "success_rate": row["dexbc"]["success_rate"],
                "episodes": row["dexbc"]["episodes"],
                "blind_success_rate": row["blind"]["success_rate"],
                "expert_success_rate": row["expert"]["success_rate"],
            },
            "dataset": str(out / "datasets" / f"{task}_{preset.teleop}"),
            "video": rollout_video(policy / "pretrained_model", task, out),
        }
    return rows


# -- the command ---------------------------------------------------------------------------


def run(args: argparse.Namespace) -> int:
    offline_defaults()
    start = time.perf_counter()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    _, root = resolve_dataset(args.dataset)
    timings: dict[str, float] = {}

    if not args.skip_analysis:
        say("[1/7] kinematic analysis")
        t0 = time.perf_counter()
        say(run_analysis(out, args.samples))
        timings["analysis_s"] = time.perf_counter() - t0

    say(f"[2/7] recording {args.episodes} episodes per task into {root}")
    t0 = time.perf_counter()
    if root.exists() and not args.reuse_dataset:
        shutil.rmtree(root)
    if not (args.reuse_dataset and episode_count(root) >= len(PINCH_TASKS) * args.episodes):
        record_demos(root, args.episodes, out)
    timings["record_s"] = time.perf_counter() - t0
    say(f"      {episode_count(root)} episodes in {timings['record_s']:.0f} s")

    say(f"[3/7] training dexbc for {args.steps} steps (lerobot-train)")
    t0 = time.perf_counter()
    from dexhand.lerobot_ext.commands.train import train

    with logged(out / "logs" / "train.log"):
        policy = train(root, "dexbc", steps=args.steps, output=out / "train", overwrite=True)
    timings["train_s"] = time.perf_counter() - t0
    say(f"      policy {policy} in {timings['train_s']:.0f} s")

    say(f"[4/7] evaluating in the dexhand env ({args.eval_episodes} episodes per task)")
    t0 = time.perf_counter()
    result = evaluate_policy(policy, out, args.eval_episodes)
    timings["eval_s"] = time.perf_counter() - t0
    from dexhand.lerobot_ext.commands.evaluate import format_table

    say(format_table(result["tasks"]))

    say("[5/7] replaying episode 0 on dexhand_sim (lerobot-replay)")
    t0 = time.perf_counter()
    rep = replay_one(root, out)
    timings["replay_s"] = time.perf_counter() - t0
    from dexhand.lerobot_ext.commands.replay import format_report

    say(format_report(rep))

    object_rows: dict[str, Any] = {}
    if not args.skip_object:
        say("[6/7] object task: demonstrations with a camera, dexbc from images, evaluation")
        t0 = time.perf_counter()
        object_rows = object_task(out / "object", args.object_preset)
        timings["object_s"] = time.perf_counter() - t0

    say("[7/7] plots and summary")
    with logged(out / "logs" / "plots.log"):
        plots = plot_results(root, result["tasks"], out)
    timings["total_s"] = time.perf_counter() - start
    summary = {
        "tasks": {**result["tasks"], **{t: r["row"] for t, r in object_rows.items()}},
        "datasets": {t: r["dataset"] for t, r in object_rows.items()},
        "object_videos": {t: r["video"] for t, r in object_rows.items()},
        "dataset": str(root),
        "policy": str(policy),
        "video": result["video"],
        "plots": plots,
        "replay": {k: rep[k] for k in ("command_error", "state_error") if k in rep},
        "timings": {k: round(v, 1) for k, v in timings.items()},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    say(f"demo finished in {timings['total_s']:.0f} s; summary: {out / 'summary.json'}")
    return 0
