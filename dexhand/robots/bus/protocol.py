"""The wire facts of the servo buses, shared by the driver and the emulator.

Numbers from the Feetech STS/SCS and Dynamixel protocol 2.0 manuals (and the bit names of
``scservo_sdk``'s ERRBIT_*). Error bits are named once, so a fault injected in the emulator
under a name comes back from the driver under the same name.
"""

from __future__ import annotations

PROTOCOLS = ("feetech-sts", "feetech-scs", "dynamixel")
# lerobot's FeetechMotorsBus protocol_version of each Feetech family (0 has sync read, 1 not).
FEETECH_PROTOCOL = {"feetech-sts": 0, "feetech-scs": 1}

# Instructions (the same numbers in both protocol families).
PING, READ, WRITE, REG_WRITE, ACTION, SYNC_READ, SYNC_WRITE = 1, 2, 3, 4, 5, 0x82, 0x83
BROADCAST = 0xFE

# Feetech: the status packet's error byte, bit value by name.
FEETECH_ERROR_BITS = {
    "voltage": 1,
    "angle_sensor": 2,
    "overheat": 4,
    "overcurrent": 8,
    "overload": 32,
}
# Dynamixel 2.0: the Hardware_Error_Status register, bit value by name; a status packet
# whose servo has one of these set carries the alert bit.
DYNAMIXEL_HW_ERROR_BITS = {
    "voltage": 1,
    "overheat": 4,
    "encoder": 8,
    "electrical_shock": 16,
    "overload": 32,
}
DXL_ALERT = 0x80
# Dynamixel 2.0 status packet error numbers (bits 0..6).
DYNAMIXEL_ERRORS = {
    1: "result fail",
    2: "instruction error",
    3: "crc error",
    4: "data range error",
    5: "data length error",
    6: "data limit error",
    7: "access error (EEPROM is locked while torque is on)",
}
DXL_ERR_ACCESS = 7

# Encoder span of one full count range, where it is not a whole turn (SCS0009: 1024 over 300 deg).
_SPAN_DEG = {"scs0009": 300.0, "scs_series": 300.0}


def ticks_per_degree(model: str, resolution: int) -> float:
    """Encoder ticks per degree of a servo model."""
    return resolution / _SPAN_DEG.get(model, 360.0)


def bit_names(value: int, bits: dict[str, int]) -> list[str]:
    """Names of the bits set in ``value``."""
    return [name for name, bit in bits.items() if value & bit]
