"""The interactive calibration of the real hand: homing pose, positive pose, range sweep.

A person at the terminal (or a test playing one, through ``prompt`` and ``stop``) puts the hand
in each pose; :func:`dexhand.robots.real.calibration.calibration_from_poses` turns the ticks read
into the calibration, which the robot validates, writes to the servos and saves.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

from lerobot.motors import MotorCalibration
from lerobot.utils.utils import move_cursor_up

from dexhand.robots.model.hand_config import HandConfig
from dexhand.robots.real.calibration import calibration_from_poses


def record_calibration(
    bus: Any,
    hand: HandConfig,
    protocol: str,
    resolution: int,
    ticks_per_deg: float,
    read_raw: Callable[[], dict[str, int]],
    prompt: Callable[[str], Any],
    sweep_done: Callable[[], bool],
) -> dict[str, MotorCalibration]:
    """Torque off, raw ticks, then the two poses and the sweep; returns the calibration."""
    bus.disable_torque()
    reset_servo_calibration(bus, protocol, resolution)
    prompt(
        "Put the hand in its homing pose: every joint at 0 deg (fingers straight and "
        "parallel, thumb in the palm plane, see the README). Press ENTER..."
    )
    zero = read_raw()
    prompt(
        "Move EVERY joint about 10-20 deg toward its positive direction (flexion toward the "
        "palm, abduction toward the thumb, thumb roll inward). Press ENTER..."
    )
    plus = read_raw()
    print(
        "Move every joint slowly through its whole range, to both end stops. "
        "Press ENTER when done..."
    )

    def show(now: dict[str, int], mins: dict[str, int], maxs: dict[str, int]) -> None:
        show_ranges(hand.joint_names, now, mins, maxs)

    mins, maxs = record_ranges(read_raw, sweep_done, show=show)
    return calibration_from_poses(hand, protocol, resolution, ticks_per_deg, zero, plus, mins, maxs)


def reset_servo_calibration(bus: Any, protocol: str, resolution: int) -> None:
    """Offset 0 and full limits, so the poses are read in raw ticks."""
    for motor in bus.motors:
        if protocol != "feetech-scs":
            bus.write("Homing_Offset", motor, 0, normalize=False)
        bus.write("Min_Position_Limit", motor, 0, normalize=False)
        bus.write("Max_Position_Limit", motor, resolution - 1, normalize=False)


def show_ranges(
    joint_names: list[str], now: dict[str, int], mins: dict[str, int], maxs: dict[str, int]
) -> None:
    """A live table of the sweep (on a terminal only), redrawn in place."""
    if not sys.stdout.isatty():
        return
    print(f"{'JOINT':<18} | {'MIN':>6} | {'POS':>6} | {'MAX':>6}")
    for n in joint_names:
        print(f"{n:<18} | {mins[n]:>6} | {now[n]:>6} | {maxs[n]:>6}")
    move_cursor_up(len(now) + 1)


def record_ranges(
    read_raw: Callable[[], dict[str, int]],
    stop: Callable[[], bool],
    period_s: float = 0.02,
    show: Callable[[dict[str, int], dict[str, int], dict[str, int]], None] | None = None,
) -> tuple[dict[str, int], dict[str, int]]:
    """Track the min and max ticks of every joint until ``stop()`` returns True."""
    first = read_raw()
    mins, maxs = dict(first), dict(first)
    while True:
        now = read_raw()
        for n, v in now.items():
            mins[n] = min(mins[n], v)
            maxs[n] = max(maxs[n], v)
        if show is not None:
            show(now, mins, maxs)
        if stop():
            return mins, maxs
        if period_s > 0:
            time.sleep(period_s)
