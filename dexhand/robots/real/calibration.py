"""Servo ticks <-> the hand's joint angles, and the calibration that links them.

The calibration is LeRobot's JSON (``{joint: MotorCalibration}``), with DexHand's meaning:

* ``homing_offset`` puts joint angle 0 at half a turn of the encoder, ``(resolution - 1) // 2``.
  Feetech STS and Dynamixel servos apply it in hardware (STS: Present = Actual - Offset;
  Dynamixel: Present = Actual + Offset); SCS servos have no such register, so the offset is
  applied here and the servo keeps reporting raw ticks.
* ``drive_mode`` 1 means the servo counts against the joint's positive direction.
* ``range_min`` / ``range_max`` are the recorded extremes in reported ticks; they are written
  to the servos' position limits and must cover the config's joint limits.

It comes from a homing pose (all joints at 0), a "positive" pose (every joint moved a little
toward its positive direction, which fixes the direction even for symmetric limits) and a sweep
through the full ranges (the interactive procedure is in
:mod:`dexhand.robots.real.calibration_procedure`). Every problem is reported with the joint and the
file.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from lerobot.motors import MotorCalibration

from dexhand.robots.model.hand_config import HandConfig
from dexhand.robots.safety import TICK_TOLERANCE_DEG, pick_tick

FIELDS = ("id", "drive_mode", "homing_offset", "range_min", "range_max")
MIN_POSE_MOVE_DEG = 3.0  # the positive pose must move each joint at least this far


class CalibrationError(ValueError):
    """A calibration that is missing, unreadable, or does not fit the hand or its servos."""


@dataclass(frozen=True)
class JointMap:
    """One joint: ``deg = sign * (ticks - center) / ticks_per_deg``."""

    name: str
    id: int
    sign: int
    center: float
    ticks_per_deg: float
    range_min: int
    range_max: int
    lower_deg: float
    upper_deg: float

    def to_deg(self, ticks: float) -> float:
        return self.sign * (ticks - self.center) / self.ticks_per_deg

    def to_ticks(
        self,
        deg: float,
        lo: float | None = None,
        hi: float | None = None,
        reference: float | None = None,
    ) -> int:
        """Nearest tick inside the calibrated range whose angle stays inside [lo, hi] deg.

        ``lo`` / ``hi``: the command's window (:func:`dexhand.robots.safety.step_window`),
        default the joint limits; rounding never steps outside it. A window narrower than a
        tick falls back to the tick next to it on ``reference``'s side (safety.pick_tick).
        """
        lo = self.lower_deg if lo is None else lo
        hi = self.upper_deg if hi is None else hi
        return pick_tick(
            deg,
            lo,
            hi,
            reference,
            self.to_deg,
            lambda d: self.center + self.sign * d * self.ticks_per_deg,
            (self.range_min, self.range_max),
        )


class TickMaps:
    """The joints' ``JointMap.to_ticks`` for a whole command in one pass of array arithmetic.

    The same operations in the same order as ``JointMap``, so the ticks are identical; only a
    joint whose nearest tick falls outside its window goes through ``to_ticks``'s search (the
    robot writes 16 goals per step: looping over the joints in Python cost about a tenth of an
    SCS loop).
    """

    def __init__(self, joints: list[JointMap]):
        self.joints = joints

        def col(field: str) -> np.ndarray:
            return np.array([float(getattr(j, field)) for j in joints])

        self.sign, self.center = col("sign"), col("center")
        self.ticks_per_deg = col("ticks_per_deg")
        self.range_min, self.range_max = col("range_min"), col("range_max")

    def to_deg(self, ticks: np.ndarray) -> np.ndarray:
        return self.sign * (ticks - self.center) / self.ticks_per_deg

    def to_ticks(
        self, deg: np.ndarray, lo: np.ndarray, hi: np.ndarray, reference: np.ndarray
    ) -> np.ndarray:
        """``JointMap.to_ticks`` of every joint (``deg`` already inside ``[lo, hi]``)."""
        ticks = np.rint(self.center + self.sign * deg * self.ticks_per_deg)  # half to even
        ticks = np.minimum(np.maximum(ticks, self.range_min), self.range_max)
        back = self.to_deg(ticks)
        outside = (back < lo - TICK_TOLERANCE_DEG) | (back > hi + TICK_TOLERANCE_DEG)
        for k in np.flatnonzero(outside):
            ticks[k] = self.joints[k].to_ticks(deg[k], lo[k], hi[k], reference[k])
        return ticks


def half_turn(resolution: int) -> int:
    return (resolution - 1) // 2


def center_ticks(protocol: str, resolution: int, homing_offset: int) -> float:
    """The reported tick value at joint angle 0."""
    if protocol == "feetech-scs":
        return float(half_turn(resolution) + homing_offset)
    return float(half_turn(resolution))


def validate_calibration(
    calibration: dict[str, MotorCalibration],
    hand: HandConfig,
    protocol: str,
    resolution: int,
    ticks_per_deg: float,
    tolerance_deg: float,
    source: str,
) -> None:
    """Raise :class:`CalibrationError` naming the joint when the calibration does not fit."""
    names = list(hand.joint_names)
    missing = [n for n in names if n not in calibration]
    extra = [n for n in calibration if n not in names]
    if missing or extra:
        raise CalibrationError(
            f"{source}: does not match the hand's joints: missing {missing}, unknown {extra}"
        )
    lower, upper = np.degrees(hand.lower), np.degrees(hand.upper)
    for k, (name, sid) in enumerate(zip(names, hand.servo_ids, strict=True)):
        c = calibration[name]
        where = f"{source}: joint '{name}'"
        if c.id != sid:
            raise CalibrationError(f"{where}: servo ID {c.id}, the hand config says {sid}")
        if c.drive_mode not in (0, 1):
            raise CalibrationError(f"{where}: drive_mode must be 0 or 1, got {c.drive_mode}")
        if not 0 <= c.range_min < c.range_max <= resolution - 1:
            raise CalibrationError(
                f"{where}: range [{c.range_min}, {c.range_max}] is not an increasing range "
                f"inside 0..{resolution - 1} ticks (wrong servo model or protocol?)"
            )
        if abs(c.homing_offset) >= resolution:
            raise CalibrationError(f"{where}: homing_offset {c.homing_offset} exceeds one turn")
        center = center_ticks(protocol, resolution, c.homing_offset)
        sign = -1 if c.drive_mode else 1
        ends = sorted(sign * (r - center) / ticks_per_deg for r in (c.range_min, c.range_max))
        if ends[0] > lower[k] + tolerance_deg or ends[1] < upper[k] - tolerance_deg:
            raise CalibrationError(
                f"{where}: calibrated range [{ends[0]:.1f}, {ends[1]:.1f}] deg does not cover "
                f"the joint limits [{lower[k]:g}, {upper[k]:g}] deg (tolerance {tolerance_deg:g} "
                "deg): re-run the calibration and sweep every joint to both of its end stops"
            )


def make_joint_maps(
    calibration: dict[str, MotorCalibration],
    hand: HandConfig,
    protocol: str,
    resolution: int,
    ticks_per_deg: float,
) -> list[JointMap]:
    """Per-joint tick <-> degree maps from a validated calibration."""
    lower, upper = np.degrees(hand.lower), np.degrees(hand.upper)
    out = []
    for k, name in enumerate(hand.joint_names):
        c = calibration[name]
        out.append(
            JointMap(
                name=name,
                id=c.id,
                sign=-1 if c.drive_mode else 1,
                center=center_ticks(protocol, resolution, c.homing_offset),
                ticks_per_deg=ticks_per_deg,
                range_min=c.range_min,
                range_max=c.range_max,
                lower_deg=float(lower[k]),
                upper_deg=float(upper[k]),
            )
        )
    return out


def load_calibration(path: Path) -> dict[str, MotorCalibration]:
    """Read LeRobot calibration JSON with errors that say what is wrong with the file."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(
            f"calibration file {path} not found: run `lerobot-calibrate --robot.type=dexhand "
            "--robot.port=... --robot.id=...` or pass --robot.calibration_file"
        )
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CalibrationError(f"calibration file {path} is corrupt (not JSON): {err}") from err
    if not isinstance(data, dict) or not data:
        raise CalibrationError(f"calibration file {path}: expected a mapping joint -> calibration")
    out = {}
    for name, entry in data.items():
        if not isinstance(entry, dict) or set(entry) != set(FIELDS):
            got = sorted(entry) if isinstance(entry, dict) else entry
            raise CalibrationError(
                f"calibration file {path}: joint '{name}' must have fields {list(FIELDS)}, "
                f"got {got}"
            )
        bad = [k for k in FIELDS if isinstance(entry[k], bool) or not isinstance(entry[k], int)]
        if bad:
            raise CalibrationError(
                f"calibration file {path}: joint '{name}': fields {bad} must be integers"
            )
        out[name] = MotorCalibration(**{k: entry[k] for k in FIELDS})
    return out


def save_calibration(path: Path, calibration: dict[str, MotorCalibration]) -> None:
    """Write LeRobot's calibration JSON (same layout as ``Robot._save_calibration``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({n: asdict(c) for n, c in calibration.items()}, indent=4))


def homing_offsets(protocol: str, resolution: int, zero_raw: dict[str, int]) -> dict[str, int]:
    """Offsets that make the homing pose read half a turn (raw ticks read with offset 0)."""
    half = half_turn(resolution)
    if protocol == "dynamixel":
        return {n: half - t for n, t in zero_raw.items()}
    return {n: t - half for n, t in zero_raw.items()}


def raw_to_reported(protocol: str, resolution: int, raw: int, offset: int) -> int:
    """What a servo reports once its homing offset is applied (raw = read with offset 0)."""
    if protocol == "feetech-sts":
        return (raw - offset) % resolution
    if protocol == "dynamixel":
        return raw + offset
    return raw


def calibration_from_poses(
    hand: HandConfig,
    protocol: str,
    resolution: int,
    ticks_per_deg: float,
    zero_raw: dict[str, int],
    plus_raw: dict[str, int],
    mins_raw: dict[str, int],
    maxs_raw: dict[str, int],
) -> dict[str, MotorCalibration]:
    """Build the calibration from the homing pose, the positive pose and the recorded sweep."""
    offsets = homing_offsets(protocol, resolution, zero_raw)
    cal = {}
    for name, sid in zip(hand.joint_names, hand.servo_ids, strict=True):
        off = offsets[name]

        def rep(raw: int, off: int = off) -> int:
            return raw_to_reported(protocol, resolution, raw, off)

        center = center_ticks(protocol, resolution, off)
        moved = (rep(plus_raw[name]) - center) / ticks_per_deg
        if abs(moved) < MIN_POSE_MOVE_DEG:
            raise CalibrationError(
                f"joint '{name}' moved {abs(moved):.1f} deg between the homing pose and the "
                f"positive pose; move every joint at least {MIN_POSE_MOVE_DEG:g} deg toward "
                "its positive direction"
            )
        lo, hi = sorted((rep(mins_raw[name]), rep(maxs_raw[name])))
        cal[name] = MotorCalibration(
            id=sid,
            drive_mode=int(moved < 0),
            homing_offset=int(off),
            range_min=int(lo),
            range_max=int(hi),
        )
    return cal
