"""``dexhand retarget-dataset``: a demonstration's human keypoints, re-targeted to another hand.

``dexhand retarget-dataset --dataset NAME --hand-config FILE.yaml --output-dataset NAME2``
reads the human hand keypoints stored with each episode of dataset ``NAME``, retargets them
(the packaged retargeter, or ``--retarget-config``) to the hand ``FILE.yaml`` and writes a
new LeRobot dataset ``NAME2`` for that hand: per frame ``observation.state`` (the joint
positions of ``dexhand_sim`` built from ``FILE.yaml`` before the action, which it then
receives) and ``action`` (the retargeted joint targets, degrees, within the design's limits;
as ``lerobot-record`` stores the teleoperator's command, before the robot's step limit), with
each episode's task.
The human demonstration is recorded once and serves every design; the new dataset replays
with ``dexhand replay --dataset NAME2 --robot.hand_config=FILE.yaml``.

Where the keypoints are read from, the first that exists:

1. a feature of the dataset whose name ends in ``keypoints`` with shape (21, 3) or (63,),
   metres, MediaPipe order, any rigid frame (NaN rows: hand not detected);
2. ``NAME/human_keypoints/episode_XXXXXX.npy`` beside the dataset, one (T, 21, 3) file per
   episode, frame-aligned with the episode (the layout ``dexhand demo`` writes).

The output carries the keypoints along (``human_keypoints/`` beside it), so it can be
re-targeted again.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

from dexhand.lerobot_ext.cli import add_command

SIDE_FOLDER = "human_keypoints"


def register(sub: argparse._SubParsersAction) -> None:
    parser = add_command(sub, "retarget-dataset", __doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="source dataset name or path")
    parser.add_argument("--hand-config", required=True, type=Path, help="the target hand YAML")
    parser.add_argument("--output-dataset", required=True, help="new dataset name or path")
    parser.add_argument("--retarget-config", type=Path, default=None, help="retarget YAML")
    parser.add_argument("--hand", choices=("right", "left"), default="right")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        summary = retarget_dataset(
            args.dataset,
            args.hand_config,
            args.output_dataset,
            retarget_config=args.retarget_config,
            hand=args.hand,
            overwrite=args.overwrite,
        )
    except (OSError, ValueError) as err:
        print(f"dexhand retarget-dataset: {err}", file=sys.stderr)
        return 2
    print(
        f"wrote {summary['output']}: {summary['episodes']} episodes, {summary['frames']} frames "
        f"for {summary['hand_config']} (keypoints from {summary['keypoints_from']}); "
        f"sim tracking mean {summary['tracking_mean_deg']:.2f} deg"
    )
    return 0


def keypoint_feature(features: dict[str, Any]) -> str | None:
    """The dataset feature holding human keypoints, if any (see the module docstring)."""
    for key, spec in features.items():
        shape = tuple(spec.get("shape", ()))
        if key.endswith("keypoints") and shape in ((21, 3), (63,)):
            return key
    return None


def episode_keypoints(ds: Any, root: Path, episode: int, length: int) -> tuple[np.ndarray, str]:
    """(length, 21, 3) keypoints of one episode, and where they came from."""
    key = keypoint_feature(ds.features)
    if key is not None:
        eps = np.asarray(ds.hf_dataset["episode_index"])
        rows = np.flatnonzero(eps == episode)
        kp = np.stack([np.asarray(ds.hf_dataset[int(i)][key], float) for i in rows])
        return kp.reshape(-1, 21, 3), f"feature {key}"
    path = root / SIDE_FOLDER / f"episode_{episode:06d}.npy"
    if not path.is_file():
        raise FileNotFoundError(
            f"{root}: episode {episode} has no human keypoints (no '*keypoints' feature of "
            f"shape (21, 3) and no {path})"
        )
    kp = np.load(path).astype(float)
    if kp.ndim != 3 or kp.shape[1:] != (21, 3):
        raise ValueError(f"{path}: expected keypoints of shape (T, 21, 3), got {kp.shape}")
    if len(kp) < length:
        raise ValueError(f"{path}: {len(kp)} frames of keypoints for an episode of {length}")
    return kp[:length], f"{root / SIDE_FOLDER}"


def retarget_dataset(
    dataset: str | Path,
    hand_config: Path,
    output: str | Path,
    retarget_config: Path | None = None,
    hand: str = "right",
    overwrite: bool = False,
) -> dict[str, Any]:
    """Write the re-targeted dataset (the module docstring); returns a summary."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from dexhand.lerobot_ext.commands.pipeline_common import (
        dataset_exists,
        offline_defaults,
        resolve_dataset,
    )
    from dexhand.robots.model.hand_config import load_hand_config
    from dexhand.teleop.retarget.config import load_retarget_config

    offline_defaults()
    repo_id, root = resolve_dataset(dataset)
    out_id, out_root = resolve_dataset(output)
    if not dataset_exists(root):
        raise FileNotFoundError(f"no LeRobot dataset at {root}")
    if out_root.resolve() == root.resolve():
        raise ValueError(f"--output-dataset {out_root} is the source dataset")
    if out_root.exists():
        if not overwrite:
            raise FileExistsError(f"{out_root} exists (use --overwrite to replace it)")
        shutil.rmtree(out_root)
    target = load_hand_config(hand_config)
    cfg = load_retarget_config(retarget_config)
    src = LeRobotDataset(repo_id, root=root)
    episodes = list(src.meta.episodes["episode_index"])
    lengths = dict(zip(episodes, src.meta.episodes["length"], strict=True))
    tasks = dict(zip(episodes, src.meta.episodes["tasks"], strict=True))
    names = [f"{n}.pos" for n in target.joint_names]
    features = {
        "observation.state": {"dtype": "float32", "shape": (len(names),), "names": names},
        "action": {"dtype": "float32", "shape": (len(names),), "names": names},
    }
    out = LeRobotDataset.create(
        out_id, int(src.fps), features, root=out_root, robot_type="dexhand_sim", use_videos=False
    )
    robot = _sim_robot(hand_config, src.fps)
    frames, errors, origin = 0, [], ""
    try:
        for episode in episodes:
            kp, origin = episode_keypoints(src, root, int(episode), int(lengths[episode]))
            state, action = retarget_episode(kp, target, cfg, robot, hand)
            task = tasks[episode][0] if len(tasks[episode]) else ""
            for s, a in zip(state, action, strict=True):
                out.add_frame({"observation.state": s, "action": a, "task": task})
            out.save_episode()
            (out_root / SIDE_FOLDER).mkdir(exist_ok=True)
            np.save(out_root / SIDE_FOLDER / f"episode_{out.num_episodes - 1:06d}.npy", kp)
            frames += len(action)
            errors.append(np.abs(state[1:] - action[:-1]))
    finally:
        robot.disconnect()
        out.finalize()
    return {
        "output": str(out_root),
        "episodes": len(episodes),
        "frames": frames,
        "hand_config": str(hand_config),
        "keypoints_from": origin,
        "tracking_mean_deg": float(np.concatenate(errors).mean()) if errors else 0.0,
    }


def _sim_robot(hand_config: Path, fps: float) -> Any:
    from dexhand.robots.sim.sim_robot import DexHandSim, DexHandSimConfig

    robot = DexHandSim(DexHandSimConfig(hand_config=Path(hand_config), control_hz=float(fps)))
    robot.connect()
    return robot


def retarget_episode(
    kp: np.ndarray, target: Any, cfg: Any, robot: Any, hand: str = "right"
) -> tuple[np.ndarray, np.ndarray]:
    """(state, action) in degrees of one episode on the design's sim, from the open hand."""
    from dexhand.teleop.retarget.retargeter import Retargeter

    rt = Retargeter(cfg, target)
    if np.isfinite(kp).all(axis=(1, 2)).any():
        rt.calibrate(kp)
    robot.reset()
    keys = [f"{n}.pos" for n in target.joint_names]
    state, action = [], []
    for frame in kp:
        obs = robot.get_observation()
        state.append([obs[k] for k in keys])
        command = rt.retarget_action(frame, hand)
        robot.send_action(command)
        action.append([command[k] for k in keys])
    return np.asarray(state, np.float32), np.asarray(action, np.float32)
