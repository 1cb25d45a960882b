"""make_bus: the checked bus of a protocol name ('feetech-sts', 'feetech-scs' or 'dynamixel')."""

from __future__ import annotations

from lerobot.motors import Motor

from dexhand.robots.bus.checked_bus import BusOptions
from dexhand.robots.bus.dynamixel import CheckedDynamixelBus
from dexhand.robots.bus.feetech import CheckedFeetechBus
from dexhand.robots.bus.protocol import FEETECH_PROTOCOL, PROTOCOLS


def make_bus(
    protocol: str,
    port: str,
    motors: dict[str, Motor],
    options: BusOptions | None = None,
) -> CheckedFeetechBus | CheckedDynamixelBus:
    """The checked bus for ``protocol`` ('feetech-sts', 'feetech-scs' or 'dynamixel')."""
    if protocol in FEETECH_PROTOCOL:
        return CheckedFeetechBus(
            port, motors, protocol_version=FEETECH_PROTOCOL[protocol], options=options
        )
    if protocol == "dynamixel":
        return CheckedDynamixelBus(port, motors, options=options)
    raise ValueError(f"unknown bus protocol {protocol!r}; choose from {', '.join(PROTOCOLS)}")
