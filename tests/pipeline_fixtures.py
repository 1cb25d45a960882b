"""Helpers of the pipeline tests: lerobot's scripts run in-process, exactly as their CLIs do."""

from __future__ import annotations

import importlib
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from dexhand.lerobot_ext.sim_clock import SimClock, sim_time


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


def train_dexbc(dataset: Path, out: Path, steps: int, log_freq: int) -> Path:
    """lerobot-train a small dexbc (hidden 64, batch 32, seed 0) on ``dataset`` into ``out``;
    returns the policy folder."""
    run_native(
        "train",
        [
            "--policy.type=dexbc",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--policy.hidden_dim=64",
            "--policy.optimizer_lr=3e-3",
            f"--dataset.repo_id=local/{dataset.name}",
            f"--dataset.root={dataset}",
            f"--output_dir={out}",
            f"--steps={steps}",
            "--batch_size=32",
            f"--save_freq={steps}",
            f"--log_freq={log_freq}",
            "--num_workers=0",
            "--env_eval_freq=0",
            "--wandb.enable=false",
            "--seed=0",
        ],
    )
    return out / "checkpoints" / "last" / "pretrained_model"


def replay_on_sim(dataset: Path, episode: int) -> Any:
    """lerobot-replay one episode of ``dataset`` on dexhand_sim; the probe of what was sent and
    observed (``dexhand replay``'s TrackingProbe)."""
    import lerobot.scripts.lerobot_replay as replay_script

    from dexhand.lerobot_ext.commands import replay as replay_cmd

    probe = replay_cmd.TrackingProbe()
    with replay_cmd.probed(probe, replay_script):
        run_native(
            "replay",
            [
                "--robot.type=dexhand_sim",
                f"--dataset.repo_id=local/{dataset.name}",
                f"--dataset.root={dataset}",
                f"--dataset.episode={episode}",
                "--play_sounds=false",
            ],
        )
    return probe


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


def dexhand_record_args(
    root: Path, episodes: int, seconds: float, fps: int, seed: int
) -> list[str]:
    """``dexhand record`` arguments: a synthetic pinch_ring hand (``seed``), no reset time.

    The retargeter's wall-clock safety net (20 ms) must not cut a solve short on a busy
    machine: recordings are compared bit for bit, so it is lifted to 10 s.
    """
    options = {"--dataset": root, "--task": "pinch_ring", "--episodes": episodes}
    options.update({"--episode-s": seconds, "--reset-s": 0, "--fps": fps})
    options["--source"] = f"synthetic:{seed}"
    args = ["record", *(str(x) for kv in options.items() for x in kv)]
    return [*args, "--", "--teleop.retarget_options={max_time_ms: 10000}"]


# -- lerobot-record on a virtual clock -------------------------------------------------------

PAUSED = "virtual-clock: paused"  # printed (stdout) when the recording stops at pause_at_frame


class VirtualClock(SimClock):
    """The product's simulated clock (:mod:`dexhand.lerobot_ext.sim_clock`) with a pause point.

    Every control period lasts 1/fps, so a T-second episode holds exactly ceil(T * fps) frames.
    ``pause_at_frame=N``: after the N-th recorded frame (counted over the whole session) the
    loop announces :data:`PAUSED` and waits there, in its sleep, as a loop waiting for its next
    tick does, until a signal ends it: a deterministic point for a Ctrl-C.
    """

    def __init__(self, fps: int, pause_at_frame: int | None = None) -> None:
        super().__init__(fps)
        self.pause_at_frame = pause_at_frame
        self.on_pause: Callable[[], None] | None = None  # replaces the announce-and-wait below

    def precise_sleep(self, seconds: float) -> None:
        super().precise_sleep(seconds)
        if self.frames == self.pause_at_frame:
            if self.on_pause is not None:
                self.on_pause()
                return
            print(PAUSED, flush=True)
            while True:
                time.sleep(0.05)


@contextmanager
def virtual_clock(fps: int, pause_at_frame: int | None = None) -> Iterator[VirtualClock]:
    """Inside, lerobot-record (in this process) runs on a :class:`VirtualClock`."""
    with sim_time(fps, VirtualClock(fps, pause_at_frame)) as clock:
        yield clock


def dexhand_on_virtual_clock(argv: list[str], fps: int, pause_at_frame: int | None = None) -> int:
    """``dexhand ARGV`` (the project CLI's ``main``) with lerobot-record on a virtual clock."""
    from dexhand.lerobot_ext.cli import main

    with virtual_clock(fps, pause_at_frame):
        return main(argv)


if __name__ == "__main__":  # python tests/pipeline_fixtures.py FPS PAUSE_AT_FRAME dexhand-args...
    sys.exit(dexhand_on_virtual_clock(sys.argv[3:], int(sys.argv[1]), int(sys.argv[2])))


def make_expert_dataset(
    root: Path, tasks: tuple[str, ...], episodes: int, steps: int, seed: int = 100
) -> float:
    """Episodes of the env's scripted expert, in lerobot-record's dexhand_sim layout.

    Returns the expert's own success rate on them (each task's env, seeded resets).
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from dexhand.envs import DexHandEnv, ScriptedExpert

    envs = {t: DexHandEnv(t, render_mode=None, terminate_on_success=False) for t in tasks}
    names = [f"{n}.pos" for n in envs[tasks[0]].joint_names]
    feature = {"dtype": "float32", "shape": (16,), "names": names}
    ds = LeRobotDataset.create(
        repo_id=f"local/{root.name}",
        fps=30,
        features={"observation.state": feature, "action": dict(feature)},
        root=root,
        robot_type="dexhand_sim",
        use_videos=False,
    )
    successes = []
    for task, env in envs.items():
        for ep in range(episodes):
            obs, _ = env.reset(seed=seed + ep)
            expert, success = ScriptedExpert(task), False
            for _ in range(steps):
                action = expert(obs)
                ds.add_frame(
                    {"observation.state": obs["agent_pos"], "action": action, "task": task}
                )
                obs, _, _, _, info = env.step(action)
                success |= bool(info["is_success"])
            ds.save_episode()
            successes.append(success)
    ds.finalize()
    for env in envs.values():
        env.close()
    return sum(successes) / len(successes)
