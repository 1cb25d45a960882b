"""``dexhand burn-in``: hours on the hand, measured, before a day of recording.

Drives the real hand (``--port``) or its emulator (``--emulate``: ``--fault KIND --fault-rate R``
repeatable, ``--port-loss-every S``) through seeded poses and the synthetic teleoperator in
turns for ``--minutes``, with reconnect and relax on; with ``--record DATASET`` lerobot-record
records ``--episode-s`` episodes from the synthetic teleoperator instead. The summary
(``--json FILE``, and the last line printed) has observations, wrong values (against the
emulator's registers), errors raised by kind, the rate per minute, RSS, port losses and
reconnects, episodes saved, lost and re-recorded, relaxed joints and each servo's peak
temperature and load. Ctrl-C stops and writes the summary so far.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

from dexhand.errors import OptionError, require_positive
from dexhand.lerobot_ext.cli import add_command
from dexhand.robots.bus.emulator_faults import FAULT_KINDS, FaultSpec
from dexhand.robots.bus.protocol import PROTOCOLS

TASK = "burn-in: synthetic teleoperation of the hand"


def register(sub: argparse._SubParsersAction) -> None:
    parser = add_command(sub, "burn-in", __doc__.splitlines()[0])
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="serial port of the real hand")
    where.add_argument("--emulate", action="store_true", help="start an emulator and drive it")
    parser.add_argument("--protocol", choices=PROTOCOLS, default="feetech-sts")
    parser.add_argument("--fault", choices=FAULT_KINDS, action="append", default=[],
                        help="emulated fault (repeatable; each with its --fault-rate)")  # fmt: skip
    parser.add_argument("--fault-rate", type=float, action="append", default=[])
    parser.add_argument("--port-loss-every", type=float, default=None, metavar="S",
                        help="the emulated adapter resets every S seconds")  # fmt: skip
    parser.add_argument("--outage-s", type=float, default=1.0, help="how long a reset lasts")
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--record", default=None, metavar="DATASET", help="record episodes")
    parser.add_argument("--episode-s", type=float, default=30.0)
    parser.add_argument("--fps", type=int, default=30)
    parser.add_argument("--reconnect-s", type=float, default=30.0)
    parser.add_argument("--calibration-file", type=Path, default=None, help="with --port")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, metavar="FILE")
    parser.set_defaults(func=run)


def fault_specs(kinds: list[str], rates: list[float]) -> list[FaultSpec]:
    """``--fault K --fault-rate R`` pairs, in order (a fault without a rate: its default)."""
    if len(rates) > len(kinds):
        raise OptionError("more --fault-rate than --fault: each rate goes after its fault")
    return [FaultSpec(k, rate=rates[i] if i < len(rates) else None) for i, k in enumerate(kinds)]


def check(args: argparse.Namespace) -> None:
    require_positive("--minutes", args.minutes)
    require_positive("--episode-s", args.episode_s)
    if not args.emulate and (args.fault or args.port_loss_every):
        raise OptionError("--fault and --port-loss-every need --emulate (a real port has its own)")
    if args.port and args.calibration_file is None:
        raise OptionError("--port needs --calibration-file (the hand's calibration)")


@contextmanager
def port_losses(emu: Any, every_s: float | None, outage_s: float, tally: Any) -> Iterator[None]:
    """Inside, the emulated adapter resets every ``every_s`` seconds, counted from the first
    read (a loss while the robot connects is a failed start, not what the burn-in measures)."""
    stop = threading.Event()

    def loop() -> None:
        while not tally.observations and not stop.wait(0.05):
            pass
        while not stop.wait(every_s):
            emu.lose_port(outage_s)

    thread = threading.Thread(target=loop, name="port-losses", daemon=True)
    if every_s:
        thread.start()
    try:
        yield
    finally:
        stop.set()


def robot_config(port: str, calibration: Path, args: argparse.Namespace) -> Any:
    from dexhand.robots.real.config_dexhand import DexHandConfig

    return DexHandConfig(port=port, protocol=args.protocol, id="burn_in",
                         calibration_file=calibration, reconnect_s=args.reconnect_s, relax=True,
                         use_load=True, use_temperature=True)  # fmt: skip


def progress(tally: Any, seconds: float) -> Any:
    """A progress bar on the terminal: time, rate, wrong values, reconnects."""
    from tqdm import tqdm

    bar = tqdm(total=round(seconds), unit="s", desc="burn-in", file=sys.stderr)
    last = [0.0]

    def tick() -> None:
        now = time.monotonic() - tally.start
        if now - last[0] >= 1.0:
            rate = tally.per_minute[-1] / max(1.0, now - 60 * (len(tally.per_minute) - 1))
            bar.n = min(bar.total, round(now))
            bar.set_postfix(hz=f"{rate:.0f}", wrong=tally.wrong, raised=sum(tally.raised.values()))
            last[0] = now

    tally.progress = tick
    return bar


def run(args: argparse.Namespace) -> int:
    check(args)
    from dexhand.lerobot_ext.burn_in import Tally

    faults = fault_specs(args.fault, args.fault_rate)
    seconds = args.minutes * 60.0
    with ExitStack() as stack:
        emu, port, calibration = None, args.port, args.calibration_file
        if args.emulate:
            emu, port, calibration = start_emulator(stack, args, faults)
        tally = Tally(emulator=emu, tick_deg=1.0 / emu.layout.ticks_per_deg if emu else 0.0)
        bar = stack.enter_context(progress_closed(progress(tally, seconds)))
        every = args.port_loss_every if emu else None
        stack.enter_context(port_losses(emu, every, args.outage_s, tally))
        robots: list[Any] = []
        saved, error = None, None
        try:
            if args.record:
                saved = record(args, robot_config(port, calibration, args), tally, robots)
            else:
                drive_for(args, robot_config(port, calibration, args), tally, robots, seconds)
        except KeyboardInterrupt:
            error = "interrupted (Ctrl-C): the summary so far"
        except ConnectionError as err:  # a port that never came back: said, then summarised
            error = f"{type(err).__name__}: {err}"
        bar.close()
        summary = tally.summary(robots[0], saved) if robots else {"observations": 0}
        summary.update(
            {"stopped": error, "faults": [f.kind for f in faults], "minutes": args.minutes}
        )
    text = json.dumps(summary, indent=2)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    print(text)
    return 0 if error is None or error.startswith("interrupted") else 1


@contextmanager
def progress_closed(bar: Any) -> Iterator[Any]:
    try:
        yield bar
    finally:
        bar.close()


def start_emulator(stack: ExitStack, args: argparse.Namespace, faults: list[FaultSpec]):
    """An emulator behind a by-id link (port resets keep the path), with its calibration."""
    from dexhand.robots.bus.emulator import ServoEmulator

    tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="dexhand-burn-in-")))
    link = tmp / "by-id" / "usb-dexhand-emulator"
    emu = ServoEmulator(args.protocol, faults=faults, seed=args.seed, link=link).start()
    stack.callback(emu.stop)
    calibration = tmp / "burn_in.json"
    calibration.write_text(json.dumps(emu.true_calibration(), indent=4))
    return emu, emu.port, calibration


def drive_for(args, config: Any, tally: Any, robots: list, seconds: float) -> None:
    """The loop without a recording: the robot and the synthetic teleoperator in this process."""
    from lerobot.teleoperators import make_teleoperator_from_config

    import dexhand.people  # noqa: F401  (registers the synthetic source)
    from dexhand.lerobot_ext.burn_in import drive
    from dexhand.robots.real.dexhand_robot import DexHand
    from dexhand.teleop.config_gesture_teleop import DexHandGestureConfig

    robot = DexHand(config)
    robots.append(robot)
    teleop = make_teleoperator_from_config(DexHandGestureConfig(source=f"synthetic:{args.seed}"))
    teleop.connect()
    robot.connect()
    try:
        drive(robot, teleop, tally, seconds, args.seed)
    finally:
        teleop.disconnect()
        if robot.is_connected:
            robot.disconnect()


def record(args, config: Any, tally: Any, robots: list) -> int:
    """lerobot-record of ``--episode-s`` episodes; returns the episodes that load afterwards."""
    import lerobot.scripts.lerobot_record as script
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from dexhand import lerobot_compat as compat
    from dexhand.lerobot_ext.burn_in import watched
    from dexhand.lerobot_ext.commands import pipeline_common as common
    from dexhand.lerobot_ext.commands import record as record_cmd

    episodes = max(1, math.ceil(args.minutes * 60.0 / args.episode_s))
    repo_id, root = common.resolve_dataset(args.record)
    before = record_cmd.saved_episodes(root)
    extra = [f"--robot.{k}={common.cli_value(getattr(config, k))}" for k in (
        "protocol", "id", "calibration_file", "reconnect_s", "relax", "use_load",
        "use_temperature")]  # fmt: skip
    extra.append("--teleop.realtime=false")  # lerobot-record paces the loop; a paced source too

    def wrap(robot: Any) -> Any:
        robots.append(robot)
        return watched(robot, tally)

    try:
        with compat.wrapped_robot_factory(script, wrap):
            record_cmd.record(
                args.record, TASK, preset="real", episodes=episodes, episode_s=args.episode_s,
                reset_s=0, fps=args.fps, source=f"synthetic:{args.seed}", port=config.port,
                extra=extra,
            )  # fmt: skip
    finally:
        if robots:  # the last loop ended without a next one to count it
            robots[0].bind_record_loop(None, False)
    if not common.dataset_exists(root):
        return 0
    ds = LeRobotDataset(repo_id, root=root)
    return len({int(i) for i in ds.hf_dataset["episode_index"]}) - before
