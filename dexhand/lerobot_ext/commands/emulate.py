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

from dexhand.errors import DexHandUserError
from dexhand.robots.bus.emulator_faults import FAULT_KINDS, FaultSpec, check_faults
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
        "--bits", default=None, help="error bits for error_bits, comma-separated (overload)"
    )
    parser.add_argument("--outage-s", type=float, default=1.0, help="how long 'reopen' lasts")
    parser.add_argument(
        "--link",
        type=Path,
        default=None,
        help="serve behind this by-id style link (printed as the port; 'reopen' moves it)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--calibration-dir", type=Path, default=None)
    parser.add_argument("--id", default=None, help="robot id: writes CALIBRATION_DIR/ID.json")
    parser.set_defaults(func=run)


def build_faults(args: argparse.Namespace) -> list[FaultSpec]:
    """The FaultSpecs of the options; an option no fault uses is an error, not ignored."""
    unused = [
        option
        for option, given, used in (
            ("--motor", args.motor is not None, bool(args.fault)),
            ("--fault-rate", args.fault_rate is not None, bool(args.fault)),
            ("--bits", args.bits is not None, "error_bits" in args.fault),
        )
        if given and not used
    ]
    if unused:
        raise DexHandUserError(
            f"{unused[0]} has no effect without a fault that uses it; add --fault KIND "
            "(--bits goes with --fault error_bits)"
        )
    bits = tuple(b.strip() for b in (args.bits or "overload").split(",") if b.strip())
    return [
        FaultSpec(kind, args.fault_rate, args.delay_ms, args.motor, bits, args.outage_s)
        for kind in args.fault
    ]


def servo_models(protocol: str) -> list[str]:
    """The servo models of ``protocol`` whose registers lerobot's control tables fully describe
    (the ``*_series`` placeholders lack a resolution or a model number)."""
    from lerobot.motors.dynamixel import tables as dxl
    from lerobot.motors.feetech import tables as ft

    from dexhand.robots.bus.emulator_servo import RegisterLayout

    models = []
    for model in sorted((dxl if protocol == "dynamixel" else ft).MODEL_CONTROL_TABLE):
        try:
            RegisterLayout(protocol, model)
        except (KeyError, ValueError):  # incomplete tables, or the other Feetech protocol
            continue
        models.append(model)
    return models


def check_model(protocol: str, model: str | None) -> None:
    """A ``--model`` the protocol has no register table for is named with the choices
    (it used to be a ``KeyError`` deep in the emulator)."""
    if model is not None and model not in (models := servo_models(protocol)):
        raise DexHandUserError(f"--model {model!r}: not a {protocol} servo; choose from {models}")


def run(args: argparse.Namespace) -> int:
    if (args.calibration_dir is None) != (args.id is None):
        raise DexHandUserError("--calibration-dir and --id go together: give both or neither")
    if args.calibration_dir is not None and args.calibration_dir.exists():
        if not args.calibration_dir.is_dir():
            raise DexHandUserError(f"--calibration-dir {args.calibration_dir} is not a folder")
    from dexhand.robots.model.hand_config import load_hand_config

    faults = build_faults(args)  # a ValueError names a fault the bus cannot inject
    hand = load_hand_config(args.hand_config)
    check_faults(faults, args.protocol, hand.servo_ids)  # before the slow lerobot import
    from dexhand.robots.bus.emulator import ServoEmulator

    check_model(args.protocol, args.model)
    emu = ServoEmulator(
        args.protocol, model=args.model, hand=hand, faults=faults, seed=args.seed, link=args.link
    )
    stop = threading.Event()  # before the port is printed: a client may stop it at once
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    emu.start()
    if args.calibration_dir is not None:  # before the port line: a client may connect at once
        path = args.calibration_dir / f"{args.id}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(emu.true_calibration(), indent=4))
    print(emu.port, flush=True)  # the first line printed, as the docstring promises
    if args.calibration_dir is not None:
        print(f"calibration written to {path}", file=sys.stderr)
    summary = ", ".join(f.kind for f in faults) or "none"
    print(f"emulating {args.protocol} ({emu.model}, 16 servos), faults: {summary}", file=sys.stderr)
    try:
        while not stop.wait(0.2):
            pass
    finally:
        emu.stop()
    return 0
