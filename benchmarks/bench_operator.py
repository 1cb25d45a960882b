"""Demonstration quality: the scene operator through the gesture teleoperator vs the expert.

Each episode runs the recording's own closed loop on ``dexhand_sim`` (one ``get_action`` and one
``send_action`` per tick, as lerobot-record on a virtual clock, without the dataset writer) for
the env's 150 ticks, and scores it with the env's success rule (the object's drift after the
turn, for ``pinch_object`` also the fingers touching it, held ``HOLD_STEPS`` ticks). The robot
draws the object of ``scene_seed + episode``, the operator the person of ``(seed, episode)``.

Usage: ``python benchmarks/bench_operator.py [--episodes N] [--tasks grasp_hold pinch_object]
[--out FILE.json]``. Measured at 32ff472 (2-core CPU, operator seed 0): grasp_hold operator
0.98 (49 of 50, scene seeds 0-49; a grasp plan's second hand watched through the hold),
pinch_object operator 0.35 (7 of 20, scene seeds 0-19; 0.24, 12 of 50, on 0-49; the aimed
pinch pre-shaped). Earlier,
(20 episodes, scene seeds 0-19, operator seed 0):
grasp_hold operator 0.50 (10/20) since the operator's hand keeps a person's range of motion
(hand_model.FINGER_ROM_DEG; 0.80 when its fingers curled past it, PIP to 115 deg, DIP to 95),
expert 0.95 (19/20); pinch_object operator 0.25 (5/20: middle 3/4, ring 1/5, index 1/10)
since the retargeter's pinch anchors and the operator's held-pinch adjustment (0.00 before),
expert 1.00 (20/20); the env's own flag on the replayed actions agrees on every episode.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

import dexhand.people  # noqa: F401  (registers the scene operator's hand-pose source)
from dexhand.robots.sim.objects import turn_fraction
from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig
from dexhand.tasks import EPISODE_STEPS, THUMB, get_task


def success(robot: DexHandSim, held: int) -> int:
    """The env's rule after this tick: consecutive ticks the success condition has held."""
    spec = get_task(robot.config.task)
    turned = turn_fraction(robot.episode_step) >= 1.0
    ok = turned and robot.scene.drift() <= spec.success_m
    if ok and spec.scene == "pinch":
        ok = robot.scene.touching() == {robot.scene_object.finger, THUMB}
    return held + 1 if ok else 0


def make_teleop(kind: str, seed: int) -> Any:
    if kind == "expert":
        from dexhand.people.expert_teleop import DexHandExpert, DexHandExpertConfig

        return DexHandExpert(DexHandExpertConfig())
    from dexhand.teleop.gesture_teleop import DexHandGesture, DexHandGestureConfig

    return DexHandGesture(DexHandGestureConfig(source=f"operator:{seed}"))


def env_replay(task: str, seed: int, actions: list[np.ndarray]) -> bool:
    """The env's own success flag for these actions replayed from ``reset(seed=...)`` (no
    start noise: dexhand_sim starts at rest), a check of the success computed above."""
    from dexhand.envs import DexHandEnv

    env = DexHandEnv(task, render_mode=None, init_noise_deg=0.0, terminate_on_success=False)
    env.reset(seed=seed)
    ok = False
    for a in actions:
        ok = env.step(a)[4]["is_success"] or ok
    env.close()
    return ok


def run_kind(task: str, kind: str, episodes: int, seed: int = 0, scene_seed: int = 0) -> dict:
    """Success per episode of one teleoperator kind on one task."""
    robot = DexHandSim(DexHandSimConfig(task=task, scene_seed=scene_seed))
    robot.connect()
    teleop = make_teleop(kind, seed)
    teleop.connect()
    out: dict[str, Any] = {"success": [], "env_success": [], "objects": [], "plan_s": [],
                           "first_action_s": []}  # fmt: skip
    for ep in range(episodes):
        if ep:
            robot.start_episode()
        teleop.bind_robot(robot)  # as lerobot-record's patch does before the episode's clock
        plan_s = getattr(getattr(getattr(teleop, "source", None), "current", None), "plan_s", 0.0)
        held, best, sent = 0, 0, []
        for tick in range(EPISODE_STEPS):
            t0 = time.perf_counter()
            action = teleop.get_action()
            if tick == 0:
                out["first_action_s"].append(time.perf_counter() - t0)
            sent.append(np.array(list(robot.send_action(action).values())))
            held = success(robot, held)
            best = max(best, held)
        out["success"].append(best >= get_task(task).hold_steps)
        out["env_success"].append(env_replay(task, scene_seed + ep, sent))
        obj = robot.scene_object
        out["objects"].append(f"{obj.shape} {1000 * max(obj.size):.0f}mm")
        out["plan_s"].append(plan_s)
    robot.disconnect()
    out["success_rate"] = float(np.mean(out["success"]))
    out["env_success_rate"] = float(np.mean(out["env_success"]))
    return out


def run(
    episodes: int = 5,
    tasks: tuple[str, ...] = ("grasp_hold", "pinch_object"),
    kinds: tuple[str, ...] = ("operator", "expert"),
    seed: int = 0,
) -> dict:
    """Success of each teleoperator kind on each task (``benchmarks/run.py`` calls it bare: a
    short preset, 5 episodes; the numbers of the report use 20)."""
    result: dict[str, Any] = {"episodes": episodes, "seed": seed, "tasks": {}}
    for task in tasks:
        for kind in kinds:
            start = time.perf_counter()
            r = run_kind(task, kind, episodes, seed)
            r["wall_s"] = time.perf_counter() - start
            result["tasks"].setdefault(task, {})[kind] = r
            n = sum(r["success"])
            rate = f"{r['success_rate']:.2f} ({n}/{episodes}; env {r['env_success_rate']:.2f})"
            print(f"{task:13s} {kind:9s} success {rate} {r['wall_s']:.0f} s", flush=True)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--tasks", nargs="+", default=["grasp_hold", "pinch_object"])
    parser.add_argument("--kinds", nargs="+", default=["operator", "expert"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    result = run(args.episodes, tuple(args.tasks), tuple(args.kinds), args.seed)
    if args.out:
        args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
