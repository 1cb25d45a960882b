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

from dexhand.robots.model.hand_config import load_hand_config
from dexhand.tasks import PINCH_TASKS, THUMB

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
    task: str,
    n_frames: int,
    rng: np.random.Generator,
    start_std: float = 1.0,
    goal_std: float = 2.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(state, action) arrays (n_frames, n_joints) in degrees for one episode of ``task``.

    ``start_std`` / ``goal_std``: per-episode jitter (deg) of the start pose (around the open
    hand) and of the goal (around the task's target).
    """
    target = toy_target(task)
    start = rng.normal(0.0, start_std, len(target))
    goal = target + rng.normal(0.0, goal_std, len(target))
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


def _create(
    root: str | Path, repo_id: str, fps: int, extra: dict, use_videos: bool = False
) -> LeRobotDataset:
    """An empty dexhand_sim-layout dataset: 16-joint state and action, plus ``extra`` features."""
    names = [f"{n}.pos" for n in toy_joint_names()]
    joints = {"dtype": "float32", "shape": (len(names),), "names": names}
    features = {"observation.state": joints, "action": dict(joints), **extra}
    return LeRobotDataset.create(
        repo_id=repo_id,
        fps=fps,
        features=features,
        root=root,
        robot_type="dexhand_sim",
        use_videos=use_videos,
    )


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
    ds = _create(root, repo_id, fps, {})
    rng = np.random.default_rng(seed)
    for _ in range(episodes_per_task):
        for task in tasks:
            state, action = toy_episode(task, n_frames, rng)
            for s, a in zip(state, action, strict=True):
                ds.add_frame({"observation.state": s, "action": a, "task": task})
            ds.save_episode()
    ds.finalize()
    return ds


# -- a variant whose target only the image tells ----------------------------------------------

# Vision toy: every episode has the same task text and starts from the same open hand; its target
# pose is one of these two toy targets, chosen by where a bright marker sits in the camera image
# (left half: the first, right half: the second). A policy blind to the image can only average.
VISION_TARGETS: tuple[str, ...] = ("pinch_index", "pinch_ring")
VISION_TASK = "reach the pose the marker calls for"
VISION_IMAGE_HW: tuple[int, int] = (96, 128)  # the dexhand env's and dexhand_sim's camera size


def toy_marker_image(variant: int, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) uint8: a dim noisy background and a 16 px bright square, left (0) or right (1)."""
    h, w = VISION_IMAGE_HW
    image = rng.integers(20, 60, size=(h, w, 3)).astype(np.uint8)
    size = 16
    x_lo = 8 if variant == 0 else w // 2 + 8
    x = int(rng.integers(x_lo, x_lo + w // 2 - size - 16 + 1))
    y = int(rng.integers(8, h - size - 8 + 1))
    image[y : y + size, x : x + size] = (230, 200, 60)
    return image


def make_toy_vision_dataset(
    root: str | Path,
    episodes_per_target: int = 2,
    n_frames: int = 30,
    fps: int = 30,
    camera: str = "front",
    seed: int = 0,
    repo_id: str = "local/dexbc_toy_vision",
    video: bool = False,
) -> LeRobotDataset:
    """The toy layout plus ``observation.images.<camera>``, whose marker sets the target pose.

    Episodes alternate between the :data:`VISION_TARGETS`; each shows its marker at a random
    place of its half, still over the episode (the scene does not move, only the hand does).
    """
    h, w = VISION_IMAGE_HW
    image_key = f"observation.images.{camera}"
    dtype = "video" if video else "image"  # a video: encoded as lerobot-record does
    image = {"dtype": dtype, "shape": (h, w, 3), "names": ["height", "width", "channels"]}
    ds = _create(root, repo_id, fps, {image_key: image}, use_videos=video)
    rng = np.random.default_rng(seed)
    for _ in range(episodes_per_target):
        for variant, target in enumerate(VISION_TARGETS):
            # Every episode starts from the exact open hand: a start-pose jitter would let a
            # policy tell the few episodes apart by their first state instead of the image. A
            # small goal jitter keeps the part of the loss no observation can explain small.
            state, action = toy_episode(target, n_frames, rng, start_std=0.0, goal_std=0.5)
            image = toy_marker_image(variant, rng)
            for s, a in zip(state, action, strict=True):
                ds.add_frame(
                    {"observation.state": s, "action": a, image_key: image, "task": VISION_TASK}
                )
            ds.save_episode()
    ds.finalize()
    return ds
