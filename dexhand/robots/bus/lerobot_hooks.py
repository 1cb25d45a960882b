"""lerobot's MotorsBus template methods (compat.BUS_OVERRIDES), through checked transactions.

Also ``disconnect``, which always releases the port: torque off is tried motor by motor and
what failed is logged, where lerobot's stops at the first motor that does not answer and keeps
the port open.
"""

from __future__ import annotations

import logging

import serial
from lerobot.utils.errors import DeviceNotConnectedError

from dexhand.robots.bus.checked_bus import CheckedBusMixin
from dexhand.robots.bus.errors import (
    BadReplyError,
    BusError,
    MissingMotorsError,
    NoReplyError,
    PortLostError,
    ServoStatusError,
)
from dexhand.robots.bus.transport import PORT_ERRORS

logger = logging.getLogger(__name__)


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
        except PortLostError:
            raise  # whatever the caller tolerates, a dead port is not a missing reply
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
        except PortLostError:
            raise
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
        self.line.lost = None  # a fresh descriptor
        self.line.buf.clear()
        self._suspect = False
        self._behind.clear()
        if handshake:
            try:
                self._handshake()
            except BaseException:  # a failed check leaves the port free for the next try
                self.port_handler.closePort()
                raise

    def ping(self, motor, num_retry: int = 0, raise_on_error: bool = False) -> int | None:
        """Model number of one motor, or None when it does not answer (a lost port raises)."""
        id_ = self._get_motor_id(motor)
        try:
            return self._ping_model(id_)
        except PortLostError:
            raise
        except (BusError, ServoStatusError):
            if raise_on_error:
                raise
            return None

    def disconnect(self, disable_torque: bool = True) -> None:
        """Torque off (unless told not to), then close the port whatever happened."""
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected.")
        try:
            if disable_torque:
                failed = self.torque_off_all()
                if failed:
                    logger.error(
                        "port '%s': torque off failed on %s; those servos may still hold torque",
                        self.port,
                        "; ".join(f"{m}: {why}" for m, why in failed.items()),
                    )
        finally:
            try:
                self.port_handler.closePort()
            except PORT_ERRORS as err:  # a dead descriptor: it is released all the same
                logger.warning("port '%s': closing it failed: %s", self.port, err)
                self.port_handler.is_open = False

    def torque_off_all(self) -> dict[str, str]:
        """Switch every motor's torque off, each on its own; returns motor -> why it failed."""
        failed: dict[str, str] = {}
        for motor in self.motors:
            try:
                self.disable_torque(motor)
            except PortLostError as err:
                return {"all motors": str(err)}
            except (BusError, ServoStatusError) as err:
                failed[motor] = str(err)
        return failed

    def _ping_model(self, motor_id: int) -> int:
        raise NotImplementedError

    def _assert_motors_exist(self) -> None:
        """Ping every configured motor; one error lists every missing, bad or flagged one.

        A motor that answers with a status error (overload, overheat, ...) is reported as such,
        not as missing; only missing or wrong motors make it a MissingMotorsError.
        """
        expected = {m.id: self.model_number_table[m.model] for m in self.motors.values()}
        found: dict[int, int] = {}
        missing: list[int] = []
        problems: dict[int, BusError | ServoStatusError] = {}
        for id_ in self.ids:
            try:
                found[id_] = self._ping_model(id_)
            except NoReplyError:
                missing.append(id_)
            except (BadReplyError, ServoStatusError) as err:
                problems[id_] = err
        wrong = {i: (expected[i], n) for i, n in found.items() if expected[i] != n}
        if not missing and not wrong and not problems:
            return
        lines = [f"motor check failed on port '{self.port}':"]
        if missing:
            labels = ", ".join(self._motor_label(i) for i in missing)
            lines.append(f"missing motor IDs {missing}: {labels} did not answer a ping")
        for i, err in problems.items():
            if isinstance(err, ServoStatusError):
                lines.append(f"{self._motor_label(i)} answers but reports {', '.join(err.flags)}")
            else:
                lines.append(f"{self._motor_label(i)}: only bad replies ({err})")
        for i, (exp, got) in wrong.items():
            lines.append(f"{self._motor_label(i)}: model number {got}, expected {exp}")
        message = "\n".join(lines)
        if missing or wrong:
            raise MissingMotorsError(message, missing)
        flagged = {i: e for i, e in problems.items() if isinstance(e, ServoStatusError)}
        if len(flagged) < len(problems):
            raise BadReplyError(message)
        first = next(iter(flagged))
        raise ServoStatusError(message, first, flagged[first].flags)
