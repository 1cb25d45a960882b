"""The learning loop's speed: what a lerobot-train step costs, and how much of it is learning.

One real ``dexhand train`` run per policy on a camera dataset like the object tasks' (the toy
vision layout of tests/toy_dataset.py: 96x128 RGB frames stored as images, 16-joint state
and action, ``EPISODES`` episodes of ``FRAMES`` frames), CPU, the train presets
(``num_workers=0``): dexbc from images at half resolution (batch 64, as the cpu learning
preset) and ACT (batch 8). lerobot-train logs, per step, ``updt_s`` (forward + backward +
optimizer step on the batch already in memory: the floor) and ``data_s`` (drawing the batch
from the dataset and preprocessing it). Reported, over the logged windows after the first:

- ``floor_steps_per_s``: 1 / updt_s, the rate if loading cost nothing;
- ``real_steps_per_s``: 1 / (updt_s + data_s), what the run gets;
- ``real_over_floor``: how many times slower the real step is (1.0: bound by the model);
- ``loader_samples_per_s``: batch size / data_s.

Evaluation (``eval``): a state-only dexbc trained briefly on the toy pinch dataset, run by
``dexhand eval`` (lerobot-eval) for ``EVAL_EPISODES`` episodes of pinch_index: one env at a
time, ``EVAL_EPISODES`` envs stepped together (lerobot's synchronous vector env), and the same
asynchronous (one process per env); episodes/s from lerobot-eval's own ``eval_s``.

Recording (``record``): ``RECORD_EPISODES`` scripted-expert episodes of grasp_hold with the
palm camera, 5 s each on simulated time (as the learning benchmark records them), in one
process and sharded over ``RECORD_WORKERS`` processes then merged by lerobot-edit-dataset
(lerobot_ext/sharded_record.py); episodes/s over the whole command, start-up and merge
included.

``dexbc_video`` and ``dexbc_video_no_cache``: the same dataset with the camera stored as a
LeRobot video (``dataset_mb``: the sizes on disk). ``dexbc_images`` reads the camera frames
from the frame cache (lerobot_ext/frame_cache.py,
``dexhand train``'s default), ``dexbc_images_no_cache`` decodes them per sample as lerobot
does; the first step of the cached run builds the cache (outside the windows kept).
"""

from __future__ import annotations

import json
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
EPISODES = 8
FRAMES = 60
_HALF = ["--policy.image_downsample=2"]
RUNS = {  # name: (camera storage, preset, steps, dexhand train flags, extra lerobot options)
    "dexbc_images": ("frames", "dexbc", 120, [], _HALF),
    "dexbc_images_no_cache": ("frames", "dexbc", 120, ["--no-frame-cache"], _HALF),
    "dexbc_video": ("video", "dexbc", 120, [], _HALF),
    "dexbc_video_no_cache": ("video", "dexbc", 120, ["--no-frame-cache"], _HALF),
    "act_images": ("frames", "act", 40, [], []),
}
EVAL_EPISODES = 10
EVAL_MODES = {"serial": ["--batch-size", "1"], "vectorised": ["--batch-size", str(EVAL_EPISODES)],
              "vectorised_async": ["--batch-size", str(EVAL_EPISODES), "--",
                                   "--eval.use_async_envs=true"]}  # fmt: skip
RECORD_EPISODES, RECORD_WORKERS = 8, 2
LOG = re.compile(r"step:(\d+) .*?updt_s:([0-9.]+) data_s:([0-9.]+)")


def _dataset(root: Path, video: bool = False) -> Path:
    code = (
        "import sys; sys.path.insert(0, 'tests'); from toy_dataset import make_toy_vision_dataset;"
        f"make_toy_vision_dataset({str(root)!r}, episodes_per_target={EPISODES // 2},"
        f" n_frames={FRAMES}, camera='palm', video={video})"
    )
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True, capture_output=True)
    return root


def _mb(root: Path, folder: str) -> float:
    return round(sum(p.stat().st_size for p in (root / folder).rglob("*") if p.is_file()) / 1e6, 2)


def _train(
    dataset: Path, out: Path, preset: str, steps: int, flags: list[str], extra: list[str]
) -> dict:
    log_freq = max(1, steps // 12)
    cmd = [sys.executable, "-m", "dexhand", "train", "--dataset", str(dataset), "--preset",
           preset, "--steps", str(steps), "--output", str(out), *flags, "--",
           f"--log_freq={log_freq}", f"--save_freq={steps}", *extra]  # fmt: skip
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        raise RuntimeError(f"dexhand train failed: {proc.stderr[-2000:]}")
    windows = [(float(u), float(d)) for s, u, d in LOG.findall(proc.stdout + proc.stderr)]
    windows = windows[1:]  # the first window holds the warm-up
    update = statistics.median(u for u, _ in windows)
    data = statistics.median(d for _, d in windows)
    batch = 64 if preset == "dexbc" else 8
    return {
        "steps": steps,
        "batch_size": batch,
        "update_s": round(update, 4),
        "data_s": round(data, 4),
        "floor_steps_per_s": round(1.0 / update, 1),
        "real_steps_per_s": round(1.0 / (update + data), 1),
        "real_over_floor": round((update + data) / update, 2),
        "loader_samples_per_s": round(batch / data, 1) if data > 0 else None,
    }


def _eval_rates(tmp: Path) -> dict:
    """Episodes/s of lerobot-eval, one env at a time against vectorised (sync and async)."""
    code = (
        "import sys; sys.path.insert(0, 'tests'); from toy_dataset import make_toy_dataset;"
        f"make_toy_dataset({str(tmp / 'pinch')!r}, episodes_per_task=2, n_frames=30)"
    )
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True, capture_output=True)
    policy = tmp / "pinch_run"
    cmd = [sys.executable, "-m", "dexhand", "train", "--dataset", str(tmp / "pinch"),
           "--steps", "20", "--output", str(policy)]  # fmt: skip
    subprocess.run(cmd, cwd=REPO, check=True, capture_output=True, timeout=900)
    out: dict = {"episodes": EVAL_EPISODES}
    for mode, flags in EVAL_MODES.items():
        folder = tmp / f"eval_{mode}"
        cmd = [sys.executable, "-m", "dexhand", "eval", "--policy",
               str(policy / "checkpoints" / "last" / "pretrained_model"), "--tasks", "pinch_index",
               "--episodes", str(EVAL_EPISODES), "--videos", "0", "--output", str(folder),
               *flags]  # fmt: skip
        subprocess.run(cmd, cwd=REPO, check=True, capture_output=True, timeout=900)
        info = json.loads((folder / "eval_info.json").read_text())["overall"]
        out[f"{mode}_episodes_per_s"] = round(info["n_episodes"] / info["eval_s"], 2)
    return out


def _record_rates(tmp: Path) -> dict:
    """Episodes/s of a simulated expert recording, serial against sharded."""
    import time

    out: dict = {"episodes": RECORD_EPISODES, "workers": RECORD_WORKERS}
    for mode, workers in (("serial", 1), ("sharded", RECORD_WORKERS)):
        code = (
            "from dexhand.lerobot_ext.learning.stages import record_demos\n"
            "if __name__ == '__main__':\n"
            f"    record_demos(__import__('pathlib').Path({str(tmp / mode)!r}), 'grasp_hold',"
            f" 'expert', {RECORD_EPISODES}, 'palm', 5.0, 0, {workers})"
        )
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True, capture_output=True,
                       timeout=1800)  # fmt: skip
        out[f"{mode}_episodes_per_s"] = round(RECORD_EPISODES / (time.perf_counter() - start), 3)
    out["speedup"] = round(out["sharded_episodes_per_s"] / out["serial_episodes_per_s"], 2)
    return out


def run() -> dict:
    result: dict = {"dataset": f"toy vision, {EPISODES} x {FRAMES} frames of 96x128 images"}
    with tempfile.TemporaryDirectory() as tmp:
        datasets = {"frames": _dataset(Path(tmp) / "vision"),
                    "video": _dataset(Path(tmp) / "vision_video", video=True)}  # fmt: skip
        result["dataset_mb"] = {  # the camera's storage on disk (frames: PNG in the parquet)
            "frames": _mb(datasets["frames"], "data"),
            "video": round(_mb(datasets["video"], "data") + _mb(datasets["video"], "videos"), 2),
        }
        for name, (storage, preset, steps, flags, extra) in RUNS.items():
            result[name] = _train(datasets[storage], Path(tmp) / name, preset, steps, flags, extra)
            print(f"{name}: {result[name]}", file=sys.stderr)
        result["eval"] = _eval_rates(Path(tmp))
        print(f"eval: {result['eval']}", file=sys.stderr)
        result["record"] = _record_rates(Path(tmp))
        print(f"record: {result['record']}", file=sys.stderr)
    return result


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
