"""The benchmark's steps, each one lerobot script or one reference policy.

* :func:`record_demos`: ``lerobot-record`` on ``dexhand_sim`` in simulated time
  (:mod:`~dexhand.lerobot_ext.sim_clock`: whole episodes, as fast as the CPU allows) with the
  task's scene (a new object per episode, scene seed = ``seed`` + episode index) and a rendered
  camera, driven by the scripted expert (``dexhand_expert``) or the gesture teleoperator fed by
  the synthetic operator who looks at the scene (``dexhand_gesture``, ``teleop.source=operator``).
  The camera is stored as LeRobot videos; training reads each frame from the frame cache
  (:mod:`~dexhand.lerobot_ext.frame_cache`), decoded once.
* :func:`train_policy`: ``lerobot-train`` through ``dexhand train`` (the project's presets).
* :func:`evaluate_policy`: ``lerobot-eval`` in the ``dexhand`` env on held-out seeds, the camera
  rendered when the policy was trained on one.
* :func:`reference_rates`: the env's scripted expert and the blind baseline (the mean recorded
  demonstration, replayed open loop) on the same seeds.
"""

from __future__ import annotations

import json
import time
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from dexhand.lerobot_ext.commands.pipeline_common import dataset_exists, episode_count
from dexhand.lerobot_ext.sim_clock import sim_time
from dexhand.tasks import FPS

# Teleoperator -> its record preset (configs/record/): the scripted expert, or the gesture
# teleoperator fed by the synthetic operator who looks at the scene.
TELEOPS = {"expert": "sim_expert", "gesture": "sim_operator"}


def record_options(
    task: str, teleop: str, camera: str, episode_s: float, seed: int
) -> dict[str, Any]:
    """The lerobot-record options of one benchmark recording (besides the dataset's)."""
    if teleop not in TELEOPS:
        raise ValueError(f"teleop must be one of {list(TELEOPS)}, got {teleop!r}")
    return {
        "preset": TELEOPS[teleop],
        "fps": FPS,
        "episode_s": episode_s,
        "reset_s": 0,
        "extra": [
            f"--robot.task={task}",
            f"--robot.camera={camera}",
            f"--robot.scene_seed={seed}",
        ],
    }


def record_demos(
    root: Path, task: str, teleop: str, episodes: int, camera: str, episode_s: float, seed: int,
    workers: int = 1,
) -> dict[str, Any]:  # fmt: skip
    """Record up to ``episodes`` demonstrations into ``root`` (a partial dataset is resumed),
    in ``workers`` shards merged by LeRobot (:mod:`~dexhand.lerobot_ext.sharded_record`)."""
    from dexhand.lerobot_ext.commands.record import record
    from dexhand.lerobot_ext.sharded_record import record_sharded

    have = episode_count(root)
    start = time.perf_counter()
    if have < episodes and workers > 1:  # the shards continue the scenes from episode `have`
        options = record_options(task, teleop, camera, episode_s, seed)
        record_sharded(record, root, task, episodes - have, workers, **options)
    elif have < episodes:
        # A resumed session's robot counts its episodes from 0 again: its scenes continue.
        options = record_options(task, teleop, camera, episode_s, seed + have)
        with sim_time(FPS):  # every episode whole, whatever the machine's load
            record(root, task, episodes=episodes - have, resume=dataset_exists(root), **options)
    return {"episodes": episode_count(root), "record_s": time.perf_counter() - start}


def successful_demos(root: Path, out: Path) -> dict[str, Any]:
    """``out``: the recording's successful episodes (``dexhand keep-successful``, replaced if
    there); ``{"episodes": kept, "removed": [source indices]}``."""
    from dexhand.lerobot_ext.commands.keep_successful import keep_successful

    kept = keep_successful(root, out, overwrite=True)
    return {"episodes": len(kept["kept"]), "removed": kept["removed"]}


def demonstrated_actions(root: Path) -> list[np.ndarray]:
    """Each episode's recorded actions (T_i, n_joints), degrees, in episode order."""
    root = Path(root).resolve()
    return [a.copy() for a in _load_actions(root, episode_count(root))]


@lru_cache(maxsize=4)
def _load_actions(root: Path, episodes: int) -> tuple[np.ndarray, ...]:
    """The dataset is read once per size (the demonstration replay and the blind baseline
    both need it; a resumed recording has another size, so it is read again)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(f"local/{root.name}", root=root)
    columns = ds.hf_dataset.select_columns(["episode_index", "action"]).with_format("numpy")
    episode = np.asarray(columns["episode_index"])
    action = np.stack(columns["action"]).astype(np.float64)
    return tuple(action[episode == e] for e in np.unique(episode))


def blind_trajectory(episodes: list[np.ndarray], steps: int) -> np.ndarray:
    """The mean demonstration (steps, n): per time step the mean over the episodes, each held
    at its last action once it ends (episodes recorded on the wall clock differ in length)."""
    if not episodes:
        raise ValueError("no demonstrations to average")
    padded = [
        np.concatenate([e, np.repeat(e[-1:], max(0, steps - len(e)), 0)])[:steps] for e in episodes
    ]
    return np.mean(padded, axis=0)


def reference_rates(
    task: str, demos_root: Path, episodes: int, seed: int
) -> dict[str, dict[str, Any]]:
    """``{"expert": R, "blind": R}`` on seeds ``seed .. seed + episodes - 1``."""
    from dexhand.envs.baselines import OpenLoop, success_rate
    from dexhand.envs.hand_env import DexHandEnv
    from dexhand.envs.scripted_expert import ScriptedExpert
    from dexhand.tasks import EPISODE_STEPS

    env = DexHandEnv(task)
    seeds = range(seed, seed + episodes)
    blind = OpenLoop(blind_trajectory(demonstrated_actions(demos_root), EPISODE_STEPS))
    return {
        "expert": {
            "success_rate": success_rate(task, ScriptedExpert(task, env.hand), seeds, env),
            "episodes": episodes,
        },
        "blind": {"success_rate": success_rate(task, blind, seeds, env), "episodes": episodes},
    }


def train_policy(
    root: Path,
    preset: str,
    steps: int,
    batch_size: int,
    output: Path,
    options: list[str],
    demos: int | None = None,
) -> tuple[Path, float]:
    """lerobot-train on ``root`` (its first ``demos`` episodes when given): (policy, seconds).

    A finished run in ``output`` is reused (the benchmark resumes where it stopped)."""
    from dexhand.lerobot_ext.commands.train import PRETRAINED, train

    policy = output / PRETRAINED
    done = output / "train_s.json"
    if done.is_file() and (policy / "config.json").is_file():
        return policy, float(json.loads(done.read_text())["train_s"])
    extra = list(options)
    if demos is not None:
        extra.append(f"--dataset.episodes=[{','.join(str(i) for i in range(demos))}]")
    start = time.perf_counter()
    threads = None if preset != "dexbc" else 2  # the image CNN uses both cores
    policy = train(
        root, preset, steps=steps, batch_size=batch_size, output=output, overwrite=True,
        threads=threads, extra=extra,
    )  # fmt: skip
    seconds = time.perf_counter() - start
    done.write_text(json.dumps({"train_s": seconds, "steps": steps}))
    return policy, seconds


def evaluate_policy(
    policy: Path, task: str, episodes: int, seed: int, output: Path, device: str
) -> dict[str, Any]:
    """lerobot-eval of ``policy`` on ``task``: ``{"success_rate", "episodes"}``."""
    from dexhand.lerobot_ext.commands.evaluate import evaluate

    extra = [f"--policy.device={device}"]  # evaluate() adds the camera a policy was trained on
    result = evaluate(
        policy, (task,), episodes=episodes, batch_size=10, videos=0, seed=seed,
        output=output, extra=extra,
    )  # fmt: skip
    return result["tasks"][task]


def demonstration_success(root: Path, task: str, seed: int) -> float:
    """Share of the recorded episodes that succeed when their actions are replayed in the env
    on the same scene (seed + episode index): how good the demonstrations are."""
    from dexhand.envs.baselines import OpenLoop, run_episode
    from dexhand.envs.hand_env import DexHandEnv

    env = DexHandEnv(task)
    episodes = demonstrated_actions(root)
    return float(
        np.mean([run_episode(env, OpenLoop(a), seed + i)[0] for i, a in enumerate(episodes)])
    )
