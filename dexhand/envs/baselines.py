"""Reference numbers of the task suite: the scripted expert and the blind baseline.

The blind baseline is the mean demonstration: the expert's action at each time step averaged
over recorded expert episodes, replayed open loop (it never looks at the observation). Where a
task's right action does not depend on the episode (the pinches, hold_cube), it does about as
well as the expert; where it does (the object tasks), it cannot, which shows that a policy has
to use what it observes. ``python -m dexhand.envs.baselines`` prints the table.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from dexhand.envs.hand_env import DexHandEnv
from dexhand.envs.scripted_expert import ScriptedExpert
from dexhand.tasks import EPISODE_STEPS, TASKS

# Seeds: demonstrations from 0.., evaluations from EVAL_SEED_BASE.. (never the same episodes).
EVAL_SEED_BASE = 10_000
Policy = Callable[[dict[str, Any]], np.ndarray]


class OpenLoop:
    """Replays a fixed trajectory (T, n_joints), degrees, whatever the observation."""

    def __init__(self, trajectory: np.ndarray):
        self.trajectory = np.asarray(trajectory, dtype=np.float32)
        self.reset()

    def reset(self) -> None:
        self._step = 0

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        action = self.trajectory[min(self._step, len(self.trajectory) - 1)]
        self._step += 1
        return action


def run_episode(env: DexHandEnv, policy: Policy, seed: int) -> tuple[bool, np.ndarray]:
    """One episode from ``reset(seed)``: (succeeded at some step, the actions sent (T, n))."""
    if hasattr(policy, "reset"):
        policy.reset()
    obs, _ = env.reset(seed=seed)
    success, actions = False, []
    for _ in range(EPISODE_STEPS):
        action = policy(obs)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        success |= bool(info["is_success"])
        if terminated or truncated:
            break
    return success, np.asarray(actions, dtype=np.float32)


def expert_actions(task: str, seeds: Iterable[int], env: DexHandEnv | None = None) -> np.ndarray:
    """The expert's actions of full-length episodes (E, EPISODE_STEPS, n_joints), degrees."""
    env = env or DexHandEnv(task, terminate_on_success=False)
    if env.terminate_on_success:
        raise ValueError("record demonstrations with terminate_on_success=False (full length)")
    expert = ScriptedExpert(task, env.hand)
    return np.stack([run_episode(env, expert, s)[1] for s in seeds])


def mean_demonstration(actions: np.ndarray) -> np.ndarray:
    """The mean expert action per time step (T, n_joints) of demonstrations (E, T, n_joints)."""
    actions = np.asarray(actions, dtype=float)
    if actions.ndim != 3 or len(actions) == 0:
        raise ValueError(f"expected demonstrations (episodes, steps, joints), got {actions.shape}")
    return actions.mean(axis=0)


def success_rate(
    task: str, policy: Policy, seeds: Iterable[int], env: DexHandEnv | None = None
) -> float:
    """Fraction of the episodes (one per seed) in which ``policy`` succeeds."""
    env = env or DexHandEnv(task)
    results = [run_episode(env, policy, s)[0] for s in seeds]
    return float(np.mean(results))


def compare(task: str, demos: int = 40, episodes: int = 40) -> dict[str, Any]:
    """Expert and blind success on ``episodes`` evaluation seeds; the blind baseline is the
    mean of ``demos`` expert episodes on other seeds."""
    blind = OpenLoop(mean_demonstration(expert_actions(task, range(demos))))
    env = DexHandEnv(task)
    seeds = range(EVAL_SEED_BASE, EVAL_SEED_BASE + episodes)
    return {
        "task": task,
        "episodes": episodes,
        "demos": demos,
        "expert_success_rate": success_rate(task, ScriptedExpert(task, env.hand), seeds, env),
        "blind_success_rate": success_rate(task, blind, seeds, env),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default=",".join(TASKS), help="comma-separated task names")
    parser.add_argument("--demos", type=int, default=40, help="expert episodes averaged")
    parser.add_argument("--episodes", type=int, default=40, help="evaluation episodes per policy")
    parser.add_argument("--json", default=None, help="also write the rows to this file")
    args = parser.parse_args(argv)
    rows = [compare(t, args.demos, args.episodes) for t in args.tasks.split(",") if t]
    print(f"{'task':<14} {'N':>4} {'expert':>8} {'blind':>8}")
    for r in rows:
        e, b = r["expert_success_rate"], r["blind_success_rate"]
        print(f"{r['task']:<14} {r['episodes']:>4} {e:>8.1%} {b:>8.1%}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
