"""The checked Dynamixel bus (protocol 2.0): its packets and its two-level error report."""

from __future__ import annotations

from lerobot.motors import Motor, MotorCalibration
from lerobot.motors.dynamixel import DynamixelMotorsBus

from dexhand.robots.bus.checked_bus import BusOptions
from dexhand.robots.bus.errors import BusError, PortLostError
from dexhand.robots.bus.frames import DXL_OVERHEAD, Frame, take_dynamixel_status
from dexhand.robots.bus.lerobot_hooks import LerobotHooksMixin
from dexhand.robots.bus.protocol import (
    DXL_ALERT,
    DYNAMIXEL_ERRORS,
    DYNAMIXEL_HW_ERROR_BITS,
    PING,
    READ,
    bit_names,
)


class CheckedDynamixelBus(LerobotHooksMixin, DynamixelMotorsBus):
    """DynamixelMotorsBus (protocol 2.0) with checked transactions."""

    def __init__(
        self,
        port: str,
        motors: dict[str, Motor],
        calibration: dict[str, MotorCalibration] | None = None,
        options: BusOptions | None = None,
    ):
        super().__init__(port, motors, calibration)
        self._init_checks(options)

    _status_overhead = DXL_OVERHEAD
    _ping_reply_bytes = 3

    def _take_status(self, buf: bytearray) -> Frame | str | None:
        return take_dynamixel_status(buf)

    def _transient_status(self, error: int) -> bool:
        """The alert bit reports a hardware condition; an error number is a refused command."""
        return not error & 0x7F

    def _addr_params(self, addr: int, length: int | None = None) -> list[int]:
        out = [addr & 0xFF, addr >> 8]
        return out if length is None else out + [length & 0xFF, length >> 8]

    def _tx_instruction(self, motor_id: int, inst: int, params: list[int]) -> int:
        n = len(params) + 3
        packet = [0, 0, 0, 0, motor_id, n & 0xFF, n >> 8, inst, *params, 0, 0]
        return self.packet_handler.txPacket(self.port_handler, packet)

    def _status_flags(self, motor_id: int, error: int) -> list[str]:
        flags = []
        number = error & 0x7F
        if number:
            flags.append(DYNAMIXEL_ERRORS.get(number, f"error {number}"))
        if error & DXL_ALERT:
            addr, _ = self.model_ctrl_table[self._id_to_model(motor_id)]["Hardware_Error_Status"]
            try:
                hw = self._read_hw_status(motor_id, addr)
            except PortLostError:
                raise
            except BusError:
                hw = 0
            flags += bit_names(hw, DYNAMIXEL_HW_ERROR_BITS)
            if not hw:
                flags.append("hardware alert")
        return flags

    def _read_hw_status(self, motor_id: int, addr: int) -> int:
        """The register itself; its reply carries the alert bit too, which is not re-checked."""
        params = self._addr_params(addr, 1)

        def send(_ids: list[int]) -> None:
            self._send(self._tx_instruction(motor_id, READ, params))

        what = f"read Hardware_Error_Status of {self._motor_label(motor_id)}"
        return self._exchange(what, [motor_id], 1, send, check_status=False)[motor_id][1][0]

    def _ping_model(self, motor_id: int) -> int:
        what = f"ping {self._motor_label(motor_id)}"
        error, params = self._single(what, motor_id, PING, [], 3)
        self._handle_status(motor_id, error, what)
        return params[0] | params[1] << 8
