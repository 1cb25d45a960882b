"""The checked Feetech bus: STS (protocol 0, sync read) and SCS (protocol 1, big-endian)."""

from __future__ import annotations

from lerobot.motors import Motor, MotorCalibration
from lerobot.motors.feetech import FeetechMotorsBus

from dexhand.robots.bus.checked_bus import BusOptions
from dexhand.robots.bus.frames import FEETECH_OVERHEAD, Frame, take_feetech_status
from dexhand.robots.bus.lerobot_hooks import LerobotHooksMixin
from dexhand.robots.bus.protocol import FEETECH_ERROR_BITS, PING, bit_names


class CheckedFeetechBus(LerobotHooksMixin, FeetechMotorsBus):
    """FeetechMotorsBus (STS: protocol 0, SCS: protocol 1) with checked transactions."""

    def __init__(
        self,
        port: str,
        motors: dict[str, Motor],
        calibration: dict[str, MotorCalibration] | None = None,
        protocol_version: int = 0,
        options: BusOptions | None = None,
    ):
        super().__init__(port, motors, calibration, protocol_version)
        self._big_endian = protocol_version == 1
        self.has_sync_read = protocol_version == 0
        self._init_checks(options)

    def _assert_byte_order(self) -> None:
        import scservo_sdk as scs

        scs.SCS_SETEND(self.protocol_version)

    _status_overhead = FEETECH_OVERHEAD

    def _take_status(self, buf: bytearray) -> Frame | str | None:
        return take_feetech_status(buf)

    def _addr_params(self, addr: int, length: int | None = None) -> list[int]:
        return [addr] if length is None else [addr, length]

    def _tx_instruction(self, motor_id: int, inst: int, params: list[int]) -> int:
        packet = [0, 0, motor_id, len(params) + 2, inst, *params, 0]
        return self.packet_handler.txPacket(self.port_handler, packet)

    def _status_flags(self, motor_id: int, error: int) -> list[str]:
        flags = bit_names(error, FEETECH_ERROR_BITS)
        return flags or [f"error byte 0x{error:02x}"]

    def _ping_model(self, motor_id: int) -> int:
        what = f"ping {self._motor_label(motor_id)}"
        self._handle_status(motor_id, self._single(what, motor_id, PING, [], 0)[0], what)
        return self._from_bytes(self.read_block(motor_id, 3, 2, f"read model number of {what[5:]}"))

    def read_calibration(self) -> dict[str, MotorCalibration]:
        if self.protocol_version == 0:
            return super().read_calibration()
        cal = {}  # SCS: no Homing_Offset register, the offset lives in software
        for motor, m in self.motors.items():
            lo = self.read("Min_Position_Limit", motor, normalize=False)
            hi = self.read("Max_Position_Limit", motor, normalize=False)
            cal[motor] = MotorCalibration(m.id, 0, 0, int(lo), int(hi))
        return cal
