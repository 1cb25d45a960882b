"""Per-family servo registers beyond position: the limits the hand writes, the extras it reads.

Feetech and Dynamixel name and scale these registers differently; the robot asks here instead
of branching on the family itself.
"""

from __future__ import annotations

from typing import Any

from dexhand.robots.real.calibration import JointMap

DXL_PWM_MAX = 885  # X-series PWM_Limit at 100 %

# Registers of the observation, per family: (feature suffix, register name).
EXTRA_REGISTERS = {
    "vel": "Present_Velocity",
    "load": {"feetech": "Present_Load", "dynamixel": "Present_Current"},
    "temp": "Present_Temperature",
}


def write_limits(
    bus: Any, family: str, protocol: str, torque_limit_pct: float, current_limit: int | None
) -> dict[int, int]:
    """Position mode and torque (Dynamixel: PWM) and current limits on every servo.

    Returns Dynamixel's raw Current_Limit per servo ID (the scale of its load readings); empty
    for Feetech.
    """
    pct = torque_limit_pct
    current_limit_raw: dict[int, int] = {}
    for motor in bus.motors:
        if family == "dynamixel":
            bus.write("Operating_Mode", motor, 3, normalize=False)  # position control
            bus.write("PWM_Limit", motor, round(DXL_PWM_MAX * pct / 100), normalize=False)
            if current_limit is not None:
                bus.write("Current_Limit", motor, current_limit, normalize=False)
            current_limit_raw[bus.motors[motor].id] = int(
                bus.read("Current_Limit", motor, normalize=False)
            )
        else:
            if protocol == "feetech-sts":
                bus.write("Operating_Mode", motor, 0, normalize=False)
                bus.write("Torque_Limit", motor, round(10 * pct), normalize=False)
                if current_limit is not None:
                    bus.write("Protection_Current", motor, current_limit, normalize=False)
            bus.write("Max_Torque_Limit", motor, round(10 * pct), normalize=False)
    return current_limit_raw


def extra_register(family: str, suffix: str) -> str:
    """The register behind an extra observation (``vel``, ``load``, ``temp``) on ``family``."""
    reg = EXTRA_REGISTERS[suffix]
    return reg[family] if isinstance(reg, dict) else reg


def to_unit(
    family: str, suffix: str, j: JointMap, raw: int, current_limit_raw: dict[int, int]
) -> float:
    """A raw extra register value in the feature's unit (deg/s, % of max torque, deg C)."""
    if suffix == "temp":
        return float(raw)
    if suffix == "vel":
        if family == "dynamixel":  # 0.229 rpm per unit
            return j.sign * raw * 0.229 * 6.0
        return j.sign * raw / j.ticks_per_deg  # steps/s
    if family == "dynamixel":
        limit = current_limit_raw.get(j.id) or 1
        return j.sign * 100.0 * raw / limit
    return j.sign * raw / 10.0  # 0.1 % units
