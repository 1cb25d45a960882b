"""``dexhand teleop --source SRC --robot dexhand_sim|dexhand``: the live gesture loop.

The loop is LeRobot's own ``teleop_loop`` (the one ``lerobot-teleoperate`` runs) on the
``dexhand_gesture`` teleoperator and the chosen robot; this command only builds the two
configs with the project's defaults, stops at the end of a finite source (unless ``--loop``),
and prints the loop rate and per-stage latency statistics at the end (``--stats-json`` writes
them). ``--display`` shows the operator's view in rerun (:mod:`dexhand.teleop.operator_view`:
the camera with the tracked hand, the pinches, what the retargeter aimed at against what the
robot reached, the stage timings); ``--display-save FILE.rrd`` writes it to a file.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from dexhand.errors import OptionError, require_at_least, require_positive

FINITE_SOURCES = ("video", "keypoints")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("teleop", help="live gesture teleoperation of the sim or real hand",
                              description=__doc__.splitlines()[0])  # fmt: skip
    p.add_argument("--source", default="synthetic",
                   help="synthetic[:SEED], webcam[:INDEX], realsense[:SERIAL], video:PATH, "
                        "keypoints:PATH.npy (default synthetic)")  # fmt: skip
    p.add_argument("--robot", default="dexhand_sim", help="robot type (dexhand_sim, dexhand)")
    p.add_argument("--hand", choices=("right", "left"), default="right")
    p.add_argument("--fps", type=int, default=30, help="loop rate cap (LeRobot --fps)")
    p.add_argument("--duration", type=float, default=None, help="seconds (default: until end)")
    p.add_argument(
        "--filter",
        default=None,
        help="default one_euro:min_cutoff=2,beta=40; lowpass[:alpha=A] | none",
    )
    p.add_argument("--retarget-config", default=None, help="retargeting YAML")
    p.add_argument("--mirrored", action="store_true", help="selfie (mirrored) camera frames")
    p.add_argument("--model-complexity", type=int, choices=(0, 1), default=None)
    p.add_argument("--realtime", action="store_true", help="pace file sources at their fps")
    p.add_argument("--loop", action="store_true", help="restart file sources at their end")
    p.add_argument("--port", default=None, help="serial port of the real hand (--robot dexhand)")
    p.add_argument("--robot-opt", action="append", default=[], metavar="KEY=VALUE",
                   help="extra robot config field (repeatable), e.g. realtime=true")  # fmt: skip
    p.add_argument(
        "--teleop-opt",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra dexhand_gesture config field (repeatable), e.g. hold_s=1",
    )
    p.add_argument("--display", action="store_true",
                   help="the operator's view in rerun: camera + landmarks, pinches, targets "
                        "vs the robot, stage timings (spawns the viewer)")  # fmt: skip
    p.add_argument("--display-save", type=Path, default=None, metavar="FILE.rrd",
                   help="write the operator's view to a rerun file")  # fmt: skip
    p.add_argument("--stats-json", type=Path, default=None, help="write the final statistics")
    p.set_defaults(func=run)


def _pairs(items: list[str], flag: str) -> list[str]:
    """``KEY=VALUE`` items as draccus ``--KEY=VALUE`` arguments; errors name the bad item."""
    out = []
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise SystemExit(f"dexhand teleop: {flag} {item!r} is not KEY=VALUE")
        out.append(f"--{key.strip()}={value}")
    return out


def _parse(config_class: type, args: list[str], what: str) -> Any:
    import draccus

    try:
        return draccus.parse(config_class=config_class, args=args)
    except SystemExit as err:  # draccus prints the reason (unknown field, bad value) first
        raise SystemExit(f"dexhand teleop: bad {what} options {args}") from err


def build_configs(args: argparse.Namespace) -> tuple[Any, Any]:
    """The ``dexhand_gesture`` and robot configs from the command line."""
    from lerobot.robots import RobotConfig

    import dexhand.lerobot_ext.registrations as registrations
    from dexhand.teleop.config_gesture_teleop import DexHandGestureConfig

    registrations.register_all()
    kind = args.source.partition(":")[0].lower()
    teleop_args = [f"--source={args.source}", f"--hand={args.hand}",
                   f"--stop_at_end={kind in FINITE_SOURCES and not args.loop}",
                   f"--loop={args.loop}", f"--realtime={args.realtime}",
                   f"--mirrored={args.mirrored}"]  # fmt: skip
    if args.filter:
        teleop_args.append(f"--filter={args.filter}")
    if args.retarget_config:
        teleop_args.append(f"--retarget_config={args.retarget_config}")
    if args.model_complexity is not None:
        teleop_args.append(f"--model_complexity={args.model_complexity}")
    if args.display:
        teleop_args.append("--display=true")
    if args.display_save:
        teleop_args.append(f"--display_save={args.display_save}")
    teleop_args += _pairs(args.teleop_opt, "--teleop-opt")
    teleop_cfg = _parse(DexHandGestureConfig, teleop_args, "dexhand_gesture")
    try:
        robot_class = RobotConfig.get_choice_class(args.robot)
    except KeyError:
        known = sorted(RobotConfig.get_known_choices())
        raise SystemExit(f"dexhand teleop: unknown robot {args.robot!r}; known: {known}") from None
    robot_args = _pairs(args.robot_opt, "--robot-opt")
    if args.port:
        robot_args.append(f"--port={args.port}")
    require_port(robot_class, robot_args, args.robot)
    return teleop_cfg, _parse(robot_class, robot_args, f"robot {args.robot!r}")


def require_port(robot_class: type, robot_args: list[str], robot: str) -> None:
    """A robot whose config has a required ``port`` (the real hand) needs ``--port``: say so
    (draccus only says "Missing required field(s) `port` for DexHandConfig")."""
    import dataclasses

    port = next((f for f in dataclasses.fields(robot_class) if f.name == "port"), None)
    required = port is not None and dataclasses.MISSING is port.default is port.default_factory
    if required and not any(a.startswith("--port=") for a in robot_args):
        raise OptionError(
            f"--robot {robot} needs --port: the hand's serial port (e.g. /dev/ttyUSB0, or the "
            "pty `dexhand emulate` prints)"
        )


def check_options(args: argparse.Namespace) -> None:
    """Ranges lerobot's loop does not check (``--fps 0`` was a ZeroDivisionError in it)."""
    require_at_least("--fps", args.fps, 1)
    require_positive("--duration", args.duration, " (leave it out to run to the source's end)")
    from dexhand.teleop.tracking import check_video_source

    check_video_source(args.source)


def run(args: argparse.Namespace) -> int:
    check_options(args)  # before the slow lerobot imports
    from lerobot.processor import make_default_processors
    from lerobot.robots import make_robot_from_config
    from lerobot.scripts.lerobot_teleoperate import teleop_loop
    from lerobot.teleoperators import make_teleoperator_from_config

    from dexhand.teleop.gesture_teleop import SourceEnded

    teleop_cfg, robot_cfg = build_configs(args)
    if args.display or args.display_save:
        try:
            import rerun  # noqa: F401
        except ImportError as err:
            raise SystemExit(f"dexhand teleop: --display needs rerun-sdk ({err})") from None
    teleop = make_teleoperator_from_config(teleop_cfg)
    robot = make_robot_from_config(robot_cfg)
    processors = make_default_processors()
    teleop.connect()
    robot.connect()
    start = time.perf_counter()
    reason = "duration"
    try:
        teleop_loop(teleop, robot, args.fps, *processors, display_data=False,
                    duration=args.duration)  # fmt: skip
    except SourceEnded:
        reason = "end of source"
    except KeyboardInterrupt:
        reason = "interrupted"
    finally:
        wall = time.perf_counter() - start
        stats = teleop.latency_stats()
        teleop.disconnect()
        robot.disconnect()
    stats.update(wall_s=wall, loop_hz=stats["frames"] / wall if wall > 0 else 0.0, stop=reason)
    print(format_stats(stats))
    if args.stats_json:
        args.stats_json.parent.mkdir(parents=True, exist_ok=True)
        args.stats_json.write_text(json.dumps(stats, indent=2))
    return 0


def format_stats(stats: dict[str, Any]) -> str:
    """A short human-readable summary of :meth:`DexHandGesture.latency_stats`."""
    lines = [
        f"\n{stats['frames']} frames in {stats['wall_s']:.1f} s ({stats['loop_hz']:.1f} Hz, "
        f"stop: {stats['stop']}), hand detected in {100 * stats['detection_rate']:.1f} %"
    ]
    for stage in ("capture", "tracking", "filter", "retarget", "total"):
        if stage in stats:
            s = stats[stage]
            lines.append(f"  {stage:<9} p50 {s['p50_ms']:7.2f} ms  p95 {s['p95_ms']:7.2f} ms")
    return "\n".join(lines)
