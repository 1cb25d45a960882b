"""``dexhand emulate``: serve 16 emulated servos on a pseudo-terminal until stopped.

The first line printed is the port path alone, so scripts can read it::

    PORT=$(dexhand emulate --protocol feetech-sts --calibration-dir /tmp/cal --id emu | head -1)

(keep the process running; ``head`` above is only an illustration of the output format).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

from dexhand.robots.bus.emulator import ServoEmulator
from dexhand.robots.bus.emulator_faults import FAULT_KINDS, FaultSpec
from dexhand.robots.bus.protocol import PROTOCOLS


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "emulate",
        help="serve an emulated 16-servo bus on a pseudo-terminal",
        description=__doc__.splitlines()[0],
    )
    parser.add_argument("--protocol", choices=PROTOCOLS, default="feetech-sts")
    parser.add_argument("--model", default=None, help="servo model (default: the protocol's)")
    parser.add_argument("--hand-config", type=Path, default=None, help="hand YAML")
    parser.add_argument(
        "--fault",
        choices=FAULT_KINDS,
        action="append",
        default=[],
        help="inject a fault into status replies (repeatable)",
    )
    parser.add_argument(
        "--fault-rate",
        type=float,
        default=None,
        help="share of replies affected (default 1 for missing and error_bits, 0.1 otherwise)",
    )
    parser.add_argument("--delay-ms", type=float, default=80.0, help="reply delay for 'late'")
    parser.add_argument("--motor", type=int, default=None, help="servo ID (missing, error_bits)")
    parser.add_argument(
        "--bits", default="overload", help="error bits for error_bits, comma-separated"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--calibration-dir", type=Path, default=None)
    parser.add_argument("--id", default=None, help="robot id: writes CALIBRATION_DIR/ID.json")
    parser.set_defaults(func=run)


def build_faults(args: argparse.Namespace) -> list[FaultSpec]:
    bits = tuple(b.strip() for b in args.bits.split(",") if b.strip())
    return [
        FaultSpec(kind, rate=args.fault_rate, delay_ms=args.delay_ms, motor=args.motor, bits=bits)
        for kind in args.fault
    ]


def run(args: argparse.Namespace) -> int:
    if (args.calibration_dir is None) != (args.id is None):
        print("error: --calibration-dir and --id go together", file=sys.stderr)
        return 2
    try:
        faults = build_faults(args)
        hand = None
        if args.hand_config is not None:
            from dexhand.robots.model.hand_config import load_hand_config

            hand = load_hand_config(args.hand_config)
        emu = ServoEmulator(
            args.protocol, model=args.model, hand=hand, faults=faults, seed=args.seed
        )
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    emu.start()
    if args.calibration_dir is not None:  # before the port line: a client may connect at once
        path = args.calibration_dir / f"{args.id}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(emu.true_calibration(), indent=4))
        print(f"calibration written to {path}", file=sys.stderr)
    print(emu.port, flush=True)
    summary = ", ".join(f.kind for f in faults) or "none"
    print(f"emulating {args.protocol} ({emu.model}, 16 servos), faults: {summary}", file=sys.stderr)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        while not stop.wait(0.2):
            pass
    finally:
        emu.stop()
    return 0
