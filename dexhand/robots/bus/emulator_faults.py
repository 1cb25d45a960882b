"""Fault injection for the servo emulator: the fault kinds, FaultSpec, and which reply each hits."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from dexhand.robots.bus.protocol import DYNAMIXEL_HW_ERROR_BITS, FEETECH_ERROR_BITS

FAULT_KINDS = (
    "drop",
    "corrupt",
    "truncate",
    "late",
    "error_bits",
    "missing",
    "disconnect",
    "reopen",  # the adapter resets: the port goes and comes back after outage_s (a new pty)
)


@dataclass
class FaultSpec:
    """One fault: ``kind`` from FAULT_KINDS; ``rate`` is the share of replies affected."""

    kind: str
    rate: float | None = None  # default: 1 for missing/error_bits, 0.1 otherwise
    delay_ms: float = 80.0  # for "late": the reply leaves this long after its request
    motor: int | None = None  # restrict to one servo ID (required for "missing")
    bits: tuple[str, ...] = ("overload",)  # for "error_bits"
    outage_s: float = 1.0  # for "reopen": how long the port is gone

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault {self.kind!r}; choose from {', '.join(FAULT_KINDS)}")
        if self.kind == "missing":
            if self.rate not in (None, 1.0):
                raise ValueError(
                    f"fault 'missing' takes no rate (a missing servo never answers), got "
                    f"{self.rate}; for a servo that answers only sometimes use 'drop' with a rate"
                )
            if self.motor is None:
                raise ValueError("fault 'missing' needs a motor ID (--motor)")
        if self.rate is None:
            self.rate = 1.0 if self.kind in ("missing", "error_bits") else 0.1
        if not 0.0 <= self.rate <= 1.0:
            raise ValueError(f"fault rate must be in [0, 1], got {self.rate}")
        if not (math.isfinite(self.delay_ms) and self.delay_ms >= 0):
            raise ValueError(f"delay_ms must be >= 0, got {self.delay_ms}")
        if self.motor is not None and (
            isinstance(self.motor, bool) or not isinstance(self.motor, int) or self.motor < 0
        ):
            raise ValueError(f"fault motor must be a servo ID, got {self.motor!r}")
        known = set(FEETECH_ERROR_BITS) | set(DYNAMIXEL_HW_ERROR_BITS)
        unknown = [b for b in self.bits if b not in known]
        if unknown:
            raise ValueError(f"unknown error bits {unknown}; choose from {sorted(known)}")
        if self.kind == "error_bits" and not self.bits:
            raise ValueError("fault 'error_bits' needs at least one error bit (--bits)")


def check_faults(faults: list[FaultSpec], protocol: str, servo_ids: list[int]) -> None:
    """Raise a ``ValueError`` for a fault this bus cannot inject, so nothing fails silently.

    A fault on a servo ID the bus does not have would hit no reply, and an error bit the
    protocol has no bit for would set nothing: both would look like a clean run.
    """
    bits = DYNAMIXEL_HW_ERROR_BITS if protocol == "dynamixel" else FEETECH_ERROR_BITS
    for f in faults:
        if f.motor is not None and f.motor not in servo_ids:
            raise ValueError(
                f"fault {f.kind!r}: motor {f.motor} is not on this bus; its servo IDs are "
                f"{min(servo_ids)}..{max(servo_ids)}"
            )
        if f.kind == "error_bits":
            wrong = [b for b in f.bits if b not in bits]
            if wrong:
                raise ValueError(
                    f"fault 'error_bits': {protocol} servos have no error bit {wrong}; "
                    f"choose from {sorted(bits)}"
                )


def is_missing(faults: list[FaultSpec], sid: int) -> bool:
    """A servo faulted as missing hears nothing and never answers."""
    return any(f.kind == "missing" and f.motor == sid for f in faults)


def draw_error_bit_faults(faults: list[FaultSpec], rng: random.Random, sid: int) -> list[FaultSpec]:
    """The "error_bits" faults that flag this status reply of servo ``sid``."""
    return [
        f
        for f in faults
        if f.kind == "error_bits" and f.motor in (None, sid) and rng.random() < f.rate
    ]


def draw_reply_faults(
    faults: list[FaultSpec], rng: random.Random, sid: int
) -> list[FaultSpec] | None:
    """The faults that hit this status reply of servo ``sid``, in order; None: it is missing."""
    hits = []
    for f in faults:
        if f.kind == "missing" and f.motor == sid:
            return None
        if (
            f.kind in ("drop", "corrupt", "truncate", "late", "disconnect", "reopen")
            and f.motor in (None, sid)
            and rng.random() < f.rate
        ):
            hits.append(f)
    return hits
