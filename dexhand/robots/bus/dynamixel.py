"""The checked Dynamixel bus (protocol 2.0): its packets and its two-level error report."""

from __future__ import annotations

from lerobot.motors import Motor, MotorCalibration
from lerobot.motors.dynamixel import DynamixelMotorsBus

from dexhand.robots.bus.checked_bus import BusOptions
from dexhand.robots.bus.errors import BusError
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

    def _rx_packet(self) -> tuple[list[int], int]:
        return self.packet_handler.rxPacket(self.port_handler, False)

    def _parse(self, rx: list[int]) -> tuple[int, int, bytes]:
        n = (rx[5] | rx[6] << 8) - 4
        return rx[4], rx[8], bytes(rx[9 : 9 + n])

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
                hw = self._transact(
                    lambda: self._read_hw_status(motor_id, addr),
                    f"read Hardware_Error_Status of {self._motor_label(motor_id)}",
                    [motor_id],
                )
            except BusError:
                hw = 0
            flags += bit_names(hw, DYNAMIXEL_HW_ERROR_BITS)
            if not hw:
                flags.append("hardware alert")
        return flags

    def _read_hw_status(self, motor_id: int, addr: int) -> int:
        self._send(self._tx_instruction(motor_id, READ, self._addr_params(addr, 1)))
        self.port_handler.setPacketTimeout(12)
        return self._receive(motor_id, 1)[1][0]

    def _ping_model(self, motor_id: int) -> int:
        what = f"ping {self._motor_label(motor_id)}"

        def attempt() -> tuple[int, bytes]:
            self._send(self._tx_instruction(motor_id, PING, []))
            self.port_handler.setPacketTimeout(14)
            return self._receive(motor_id, 3)

        error, params = self._transact(attempt, what, [motor_id])
        self._handle_status(motor_id, error, what)
        return params[0] | params[1] << 8
