"""lerobot's MotorsBus template methods (compat.BUS_OVERRIDES), through checked transactions."""

from __future__ import annotations

import serial

from dexhand.robots.bus.checked_bus import CheckedBusMixin
from dexhand.robots.bus.errors import BusError, MissingMotorsError, ServoStatusError


class LerobotHooksMixin(CheckedBusMixin):
    """Replaces the transaction methods a lerobot ``SerialMotorsBus`` calls with checked ones."""

    def _read(
        self,
        address: int,
        length: int,
        motor_id: int,
        *,
        num_retry: int = 0,
        raise_on_error: bool = True,
        err_msg: str = "",
    ) -> tuple[int, int, int]:
        try:
            data = self.read_block(motor_id, address, length, err_msg)
        except (BusError, ServoStatusError):
            if raise_on_error:
                raise
            return 0, -1, 0
        return self._from_bytes(data), self._comm_success, 0

    def _write(
        self,
        addr: int,
        length: int,
        motor_id: int,
        value: int,
        *,
        num_retry: int = 0,
        raise_on_error: bool = True,
        err_msg: str = "",
    ) -> tuple[int, int]:
        try:
            self.write_block(motor_id, addr, self._to_bytes(value, length), err_msg)
        except (BusError, ServoStatusError):
            if raise_on_error:
                raise
            return -1, 0
        return self._comm_success, 0

    def _sync_read(
        self,
        addr: int,
        length: int,
        motor_ids: list[int],
        *,
        num_retry: int = 0,
        raise_on_error: bool = True,
        err_msg: str = "",
    ) -> tuple[dict[int, int], int]:
        blocks = self.sync_read_block(motor_ids, addr, length, err_msg)
        return {id_: self._from_bytes(b) for id_, b in blocks.items()}, self._comm_success

    def _sync_write(
        self,
        addr: int,
        length: int,
        ids_values: dict[int, int],
        num_retry: int = 0,
        raise_on_error: bool = True,
        err_msg: str = "",
    ) -> int:
        self.sync_write_block(
            addr, length, {i: self._to_bytes(v, length) for i, v in ids_values.items()}
        )
        return self._comm_success

    def _connect(self, handshake: bool = True) -> None:
        """Open the port (errors name it), then the handshake, whose errors stay unwrapped."""
        try:
            if not self.port_handler.openPort():
                raise OSError("the SDK could not open it")
        except (OSError, serial.SerialException) as err:
            raise ConnectionError(
                f"could not open serial port '{self.port}': {err} (is it the right port? "
                "`lerobot-find-port` lists them; `dexhand emulate` prints an emulated one)"
            ) from err
        if handshake:
            self._handshake()

    def ping(self, motor, num_retry: int = 0, raise_on_error: bool = False) -> int | None:
        """Model number of one motor, or None when it does not answer."""
        id_ = self._get_motor_id(motor)
        try:
            return self._ping_model(id_)
        except (BusError, ServoStatusError):
            if raise_on_error:
                raise
            return None

    def _ping_model(self, motor_id: int) -> int:
        raise NotImplementedError

    def _assert_motors_exist(self) -> None:
        """Ping every configured motor; one error lists all missing or wrong ones."""
        expected = {m.id: self.model_number_table[m.model] for m in self.motors.values()}
        found = {}
        for id_ in self.ids:
            model_nb = self.ping(id_)
            if model_nb is not None:
                found[id_] = model_nb
        missing = [id_ for id_ in self.ids if id_ not in found]
        wrong = {i: (expected[i], n) for i, n in found.items() if expected[i] != n}
        if not missing and not wrong:
            return
        lines = [f"motor check failed on port '{self.port}':"]
        if missing:
            labels = ", ".join(self._motor_label(i) for i in missing)
            lines.append(f"missing motor IDs {missing}: {labels} did not answer a ping")
        for i, (exp, got) in wrong.items():
            lines.append(f"{self._motor_label(i)}: model number {got}, expected {exp}")
        raise MissingMotorsError("\n".join(lines), missing)
