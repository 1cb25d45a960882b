"""A tiny synthetic LeRobotDataset of the pinch tasks, for tests and benchmarks.

Each episode starts near the open hand, eases towards a task-specific target pose (with a
per-episode jitter) and holds it; the state follows the commanded action with a first-order
lag, as a position-controlled servo does. The layout is the one ``lerobot-record`` writes for
``dexhand_sim``: ``observation.state`` and ``action`` with the 16 ``<joint>.pos`` names (degrees)
and the task name per episode. No video, so it is fast to write and to read. Test-only code:
the tests import it as ``toy_dataset``, ``benchmarks/bench_policy.py`` by the path of this folder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from dexhand.lerobot_ext.tasks import PINCH_TASKS, THUMB
from dexhand.robots.model.hand_config import load_hand_config

TOY_TASKS: tuple[str, ...] = tuple(PINCH_TASKS)

# Target poses in degrees, 4 joints per chain: the thumb's per task, the pinching finger's.
_THUMB_TO = {
    "pinch_index": [40.0, 30.0, 20.0, 15.0],
    "pinch_middle": [55.0, 45.0, 25.0, 20.0],
    "pinch_ring": [70.0, 60.0, 30.0, 25.0],
}
_FINGER_FLEX = [45.0, 0.0, 40.0, 30.0]


def toy_joint_names() -> list[str]:
    """The joint names of the default hand, servo-ID order."""
    return list(load_hand_config().joint_names)


def toy_target(task: str) -> np.ndarray:
    """The target pose (all joints, degrees) of a toy task."""
    chains = [c.name for c in load_hand_config().chains]
    q = np.zeros(4 * len(chains))
    finger, thumb = chains.index(PINCH_TASKS[task]), chains.index(THUMB)
    q[4 * finger : 4 * finger + 4] = _FINGER_FLEX
    q[4 * thumb : 4 * thumb + 4] = _THUMB_TO[task]
    return q


def toy_episode(
    task: str, n_frames: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """(state, action) arrays (n_frames, n_joints) in degrees for one episode of ``task``."""
    target = toy_target(task)
    start = rng.normal(0.0, 1.0, len(target))
    goal = target + rng.normal(0.0, 2.0, len(target))
    t = np.linspace(0.0, 1.0, n_frames)[:, None]
    ease = np.clip(t / 0.6, 0.0, 1.0)
    ease = ease * ease * (3 - 2 * ease)  # smoothstep: reach the goal at 60 % and hold
    action = start + (goal - start) * ease
    state = np.empty_like(action)
    q = start.copy()
    for i, a in enumerate(action):
        state[i] = q
        q = q + 0.5 * (a - q)  # first-order servo lag
    return state.astype(np.float32), action.astype(np.float32)


def make_toy_dataset(
    root: str | Path,
    episodes_per_task: int = 2,
    n_frames: int = 30,
    fps: int = 30,
    tasks: tuple[str, ...] = TOY_TASKS,
    seed: int = 0,
    repo_id: str = "local/dexbc_toy",
) -> LeRobotDataset:
    """Write the toy dataset under ``root`` (must not exist) and return it, finalised."""
    names = [f"{n}.pos" for n in toy_joint_names()]
    features = {
        "observation.state": {"dtype": "float32", "shape": (len(names),), "names": names},
        "action": {"dtype": "float32", "shape": (len(names),), "names": names},
    }
    ds = LeRobotDataset.create(
        repo_id=repo_id,
        fps=fps,
        features=features,
        root=root,
        robot_type="dexhand_sim",
        use_videos=False,
    )
    rng = np.random.default_rng(seed)
    for _ in range(episodes_per_task):
        for task in tasks:
            state, action = toy_episode(task, n_frames, rng)
            for s, a in zip(state, action, strict=True):
                ds.add_frame({"observation.state": s, "action": a, "task": task})
            ds.save_episode()
    ds.finalize()
    return ds
