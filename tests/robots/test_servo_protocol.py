"""One table of wire facts: an error bit injected under a name is reported under that name."""

from __future__ import annotations

import pytest
from bus_fixtures import FAST_TIMEOUT_MS
from lerobot.motors import Motor, MotorNormMode

from dexhand.robots.bus.checked_bus import BusOptions
from dexhand.robots.bus.emulator_faults import FaultSpec
from dexhand.robots.bus.errors import ServoStatusError
from dexhand.robots.bus.factory import make_bus

# Written from the manuals (not imported): Feetech status byte, Dynamixel Hardware_Error_Status.
FEETECH_BITS = {"voltage", "angle_sensor", "overheat", "overcurrent", "overload"}
DYNAMIXEL_BITS = {"voltage", "overheat", "encoder", "electrical_shock", "overload"}
CASES = [("feetech-sts", b) for b in sorted(FEETECH_BITS)] + [
    ("dynamixel", b) for b in sorted(DYNAMIXEL_BITS)
]


@pytest.mark.parametrize(("protocol", "bit"), CASES)
def test_injected_error_bit_comes_back_by_the_same_name(emulator_factory, protocol, bit):
    emu = emulator_factory(protocol)
    motors = {
        n: Motor(i, emu.model, MotorNormMode.DEGREES)
        for n, i in zip(emu.hand.joint_names, emu.hand.servo_ids, strict=True)
    }
    bus = make_bus(protocol, emu.port, motors, BusOptions(timeout_margin_ms=FAST_TIMEOUT_MS))
    bus.connect()
    emu.faults = [FaultSpec("error_bits", motor=3, bits=(bit,))]
    with pytest.raises(ServoStatusError) as info:
        bus.read_registers(["Present_Position"])
    assert info.value.motor_id == 3
    assert info.value.flags == [bit]
    bus.disconnect(disable_torque=False)


def test_emulator_rejects_an_unknown_bit_name():
    with pytest.raises(ValueError, match="unknown error bits"):
        FaultSpec("error_bits", motor=1, bits=("angle",))
