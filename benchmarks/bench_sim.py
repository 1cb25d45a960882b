"""MuJoCo twin and task suite speed: ticks per second against real time, env step rate.

One control tick is 1/30 s of simulated time (17 physics steps of 1.96 ms), so the real-time
factor is ticks/s divided by 30. Also reports the joint tracking error of ``dexhand_sim`` on a
smooth move (lag while moving, error after settling), the numbers behind TRACKING_TOL_DEG.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402


def _rate(fn: Callable[[], None], seconds: float = 1.5, min_calls: int = 20) -> float:
    """Calls per second of ``fn`` over about ``seconds`` of wall time."""
    fn()  # warm up (renderer creation, caches)
    calls, start = 0, time.perf_counter()
    while calls < min_calls or time.perf_counter() - start < seconds:
        fn()
        calls += 1
    return calls / (time.perf_counter() - start)


def _robot_numbers() -> dict:
    from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig

    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, camera in (("robot_loop_hz", None), ("robot_loop_with_camera_hz", "front")):
            robot = DexHandSim(DexHandSimConfig(calibration_dir=Path(tmp), camera=camera))
            robot.connect()
            rng = np.random.default_rng(0)
            keys = [f"{n}.pos" for n in robot.joint_names]

            def loop(robot=robot, rng=rng, keys=keys) -> None:
                robot.get_observation()
                goal = rng.uniform(robot.lower_deg, robot.upper_deg) * 0.3
                robot.send_action(dict(zip(keys, goal.tolist(), strict=True)))

            out[label] = round(_rate(loop), 1)
            if camera is None:
                sim = robot.sim
                out["ticks_per_s"] = round(_rate(sim.tick), 1)
                out["physics_steps_per_tick"] = sim.n_substeps
                out["realtime_factor"] = round(out["ticks_per_s"] * sim.dt, 1)
                out.update(_tracking(robot))
            robot.disconnect()
    out["control_hz"] = 30.0
    return out


def _tracking(robot) -> dict:
    """Lag during a 0.5 s straight move from the open hand to a mid-range pose, and the
    error after holding it another 0.5 s."""
    robot.reset()
    goal = 0.5 * (robot.lower_deg + robot.upper_deg)
    keys = [f"{n}.pos" for n in robot.joint_names]
    lag = 0.0
    for s in np.linspace(0.0, 1.0, 16)[1:]:
        sent = robot.send_action(dict(zip(keys, (s * goal).tolist(), strict=True)))
        obs = robot.get_observation()
        lag = max(lag, max(abs(obs[k] - sent[k]) for k in keys))
    for _ in range(15):
        robot.send_action(dict(zip(keys, goal.tolist(), strict=True)))
    obs = robot.get_observation()
    settled = max(abs(obs[k] - g) for k, g in zip(keys, goal, strict=True))
    return {
        "tracking_lag_moving_deg": round(lag, 3),
        "tracking_error_settled_deg": round(settled, 4),
    }


def _env_numbers() -> dict:
    import gymnasium as gym

    from dexhand.envs import ScriptedExpert, gym_id
    from dexhand.tasks import PINCH_TASK_NAMES

    pinch = PINCH_TASK_NAMES[0]
    cube = "hold_cube"  # the fixed-scene object task (the drawn-object tasks plan per episode)
    out: dict = {}
    for task, obs_type in ((pinch, "state"), (cube, "state"), (pinch, "pixels_agent_pos")):
        env = gym.make(gym_id(task), obs_type=obs_type)
        expert = ScriptedExpert(task, env.unwrapped.hand)
        state = {"obs": env.reset(seed=0)[0]}

        def step(env=env, expert=expert, state=state) -> None:
            obs, _, terminated, truncated, _ = env.step(expert(state["obs"]))
            if terminated or truncated:
                expert.reset()
                obs, _ = env.reset()
            state["obs"] = obs

        suffix = "" if obs_type == "state" else "_pixels"
        out[f"env_{task}{suffix}_steps_per_s"] = round(_rate(step), 1)
        env.close()
    return out


def run() -> dict:
    result = {**_robot_numbers(), **_env_numbers()}
    result["note"] = (
        "realtime_factor = simulated seconds per wall second of HandSim.tick alone "
        "(1 tick = 1/30 s); robot/env rates include observation building (and rendering "
        "128x96 where named)"
    )
    return result


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
