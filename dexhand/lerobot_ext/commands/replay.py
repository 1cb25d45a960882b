"""``dexhand replay``: lerobot-replay of a recorded episode, with the joint tracking error.

lerobot's replay loop runs unchanged; the robot it builds is observed (not altered) so that
afterwards we can report how closely the hand followed: the *command error* (each action
against the joint positions read one tick later) and the *state error* (the replayed joint
positions against the ``observation.state`` recorded in the dataset).
"""

from __future__ import annotations

import argparse
import json
from contextlib import AbstractContextManager
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from dexhand import lerobot_compat as compat
from dexhand.errors import OptionError
from dexhand.lerobot_ext.cli import add_command
from dexhand.lerobot_ext.commands.pipeline_common import (
    OUTPUTS_ROOT,
    add_passthrough,
    dataset_exists,
    lerobot_args,
    options_from,
    passthrough,
    resolve_dataset,
    run_lerobot,
)

ROBOTS = {"sim": "dexhand_sim", "real": "dexhand"}


def register(sub: argparse._SubParsersAction) -> None:
    parser = add_command(sub, "replay", __doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="dataset name under datasets/ or a path")
    parser.add_argument("--episode", type=int, default=0)
    parser.add_argument("--robot", choices=sorted(ROBOTS), default="sim")
    parser.add_argument("--port", default=None, help="serial port of the real hand (or emulator)")
    parser.add_argument("--report", type=Path, default=None, help="tracking-error JSON path")
    add_passthrough(parser, "replay")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if (
        args.robot == "real"
        and not args.port
        and not any(a.startswith("--robot.port=") for a in passthrough(args))
    ):
        raise SystemExit("--robot real needs --port (e.g. /dev/ttyUSB0 or a `dexhand emulate` pty)")
    report = replay(**options_from(args, replay, robot=ROBOTS[args.robot]))
    print(format_report(report))
    return 0


class TrackingProbe:
    """Keeps a copy of every action sent to a robot and every observation read from it."""

    def __init__(self) -> None:
        self.sent: list[dict[str, float]] = []
        self.observed: list[dict[str, float]] = []

    def attach(self, robot: Any) -> Any:
        send, observe = robot.send_action, robot.get_observation

        def send_action(action: dict[str, Any]) -> dict[str, Any]:
            out = send(action)
            self.sent.append({k: float(v) for k, v in (out or action).items()})
            return out

        def get_observation() -> dict[str, Any]:
            obs = observe()
            self.observed.append({k: float(v) for k, v in obs.items() if k.endswith(".pos")})
            return obs

        robot.send_action, robot.get_observation = send_action, get_observation
        return robot


def probed(probe: TrackingProbe, script: ModuleType) -> AbstractContextManager[None]:
    """Attach ``probe`` to the robot that a lerobot script module creates (scoped)."""
    return compat.wrapped_robot_factory(script, probe.attach)


def _stats(err: np.ndarray, names: list[str]) -> dict[str, Any]:
    if err.size == 0:
        return {"frames": 0}
    absn = np.abs(err)
    return {
        "frames": int(err.shape[0]),
        "mean_deg": float(absn.mean()),
        "p95_deg": float(np.percentile(absn, 95)),
        "max_deg": float(absn.max()),
        "per_joint_mean_deg": dict(zip(names, absn.mean(0).round(3).tolist(), strict=True)),
    }


def tracking_report(
    probe: TrackingProbe, names: list[str], recorded_state: np.ndarray | None
) -> dict[str, Any]:
    """Command error (action t vs joints at t+1) and state error (vs recorded state)."""
    keys = [f"{n}.pos" if not n.endswith(".pos") else n for n in names]
    sent = np.array([[s[k] for k in keys] for s in probe.sent]).reshape(-1, len(keys))
    seen = np.array([[o[k] for k in keys] for o in probe.observed]).reshape(-1, len(keys))
    n = min(len(sent), len(seen) - 1)
    report: dict[str, Any] = {
        "command_error": _stats(seen[1 : n + 1] - sent[:n], [k[:-4] for k in keys]),
    }
    if recorded_state is not None:
        m = min(len(seen), len(recorded_state))
        report["state_error"] = _stats(seen[:m] - recorded_state[:m], [k[:-4] for k in keys])
    return report


def writable_parent(option: str, path: Path) -> None:
    """The folder ``path`` goes into must be a folder (or creatable): checked before the replay
    runs, not after it as a bare "File exists"."""
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OptionError(f"{option} {path}: {parent} is a file, not a folder")
            return


def check_episode(repo_id: str, root: Path, episode: int) -> None:
    """Raise an :class:`OptionError` naming ``episode`` and the dataset's episode count when the
    dataset lacks it (lerobot only says "Instruction 'train' corresponds to no data!")."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata(repo_id, root=root)
    total = int(meta.total_episodes)
    if not 0 <= episode < total or episode not in set(meta.episodes["episode_index"]):
        have = {0: "no episodes", 1: "1 episode (--episode 0)"}.get(
            total, f"{total} episodes (--episode 0 to {total - 1})"
        )
        raise OptionError(f"no episode {episode} in {root}: it has {have}")


def replay(
    dataset: str | Path,
    episode: int = 0,
    robot: str = "dexhand_sim",
    port: str | None = None,
    report: Path | None = None,
    extra: list[str] | None = None,
) -> dict[str, Any]:
    """Run lerobot-replay of ``episode``; returns (and writes) the tracking-error report."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    repo_id, root = resolve_dataset(dataset)
    if not dataset_exists(root):
        raise SystemExit(f"no LeRobot dataset at {root}")
    check_episode(repo_id, root, episode)
    if report is not None:
        writable_parent("--report", Path(report))
    ds = LeRobotDataset(repo_id, root=root, episodes=[episode])
    options: dict[str, Any] = {
        "robot.type": robot,
        "dataset.repo_id": repo_id,
        "dataset.root": root,
        "dataset.episode": episode,
        "dataset.fps": ds.fps,
        "play_sounds": False,
    }
    if robot == "dexhand_sim":
        options["robot.control_hz"] = ds.fps
    if port:
        options["robot.port"] = port
    probe = TrackingProbe()
    import lerobot.scripts.lerobot_replay as script

    with probed(probe, script):
        run_lerobot("replay", lerobot_args(options, extra))
    state = np.stack([np.asarray(x) for x in ds.hf_dataset["observation.state"]])
    names = list(ds.features["action"]["names"])
    result = {"dataset": str(root), "episode": episode, "robot": robot, "fps": ds.fps}
    result.update(tracking_report(probe, names, state))
    report = report or OUTPUTS_ROOT / "replay" / f"{root.name}_episode{episode}_{robot}.json"
    report.parent.mkdir(parents=True, exist_ok=True)
    report.write_text(json.dumps(result, indent=2))
    result["report"] = str(report)
    return result


def format_report(result: dict[str, Any]) -> str:
    lines = [f"replayed {result['dataset']} episode {result['episode']} on {result['robot']}"]
    for key, label in (
        ("command_error", "command -> next reading"),
        ("state_error", "vs recorded"),
    ):
        st = result.get(key)
        if st and st.get("frames"):
            lines.append(
                f"  {label:24s} mean {st['mean_deg']:.2f} deg, p95 {st['p95_deg']:.2f}, "
                f"max {st['max_deg']:.2f} over {st['frames']} frames"
            )
    if "report" in result:
        lines.append(f"  report: {result['report']}")
    return "\n".join(lines)
