"""Fault injection for the servo emulator: the fault kinds, FaultSpec, and which reply each hits."""

from __future__ import annotations

import random
from dataclasses import dataclass

from dexhand.robots.bus.protocol import DYNAMIXEL_HW_ERROR_BITS, FEETECH_ERROR_BITS

FAULT_KINDS = ("drop", "corrupt", "truncate", "late", "error_bits", "missing", "disconnect")


@dataclass
class FaultSpec:
    """One fault: ``kind`` from FAULT_KINDS; ``rate`` is the share of replies affected."""

    kind: str
    rate: float | None = None  # default: 1 for missing/error_bits, 0.1 otherwise
    delay_ms: float = 80.0  # for "late"
    motor: int | None = None  # restrict to one servo ID (required for "missing")
    bits: tuple[str, ...] = ("overload",)  # for "error_bits"

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault {self.kind!r}; choose from {', '.join(FAULT_KINDS)}")
        if self.rate is None:
            self.rate = 1.0 if self.kind in ("missing", "error_bits") else 0.1
        if not 0.0 <= self.rate <= 1.0:
            raise ValueError(f"fault rate must be in [0, 1], got {self.rate}")
        if self.kind == "missing" and self.motor is None:
            raise ValueError("fault 'missing' needs a motor ID")
        if self.delay_ms < 0:
            raise ValueError(f"delay_ms must be >= 0, got {self.delay_ms}")
        known = set(FEETECH_ERROR_BITS) | set(DYNAMIXEL_HW_ERROR_BITS)
        unknown = [b for b in self.bits if b not in known]
        if unknown:
            raise ValueError(f"unknown error bits {unknown}; choose from {sorted(known)}")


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
            f.kind in ("drop", "corrupt", "truncate", "late", "disconnect")
            and f.motor in (None, sid)
            and rng.random() < f.rate
        ):
            hits.append(f)
    return hits
