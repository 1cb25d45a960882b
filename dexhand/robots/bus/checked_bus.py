"""Checked transactions, so that lerobot's Feetech and Dynamixel buses never return stale data.

Measured (SPEC §5): when a reply arrives after the packet timeout, its bytes stay in the input
buffer and lerobot's bus hands them to the *next* request as if they were its answer. The
checked buses keep lerobot's classes (calibration helpers, setup-motors, tables) and replace
only the five transaction methods (``ping``, ``_read``, ``_write``, ``_sync_read``,
``_sync_write``) with checked ones:

* before each transaction the input buffer is flushed, and after a failed one the line is
  drained until it has been quiet for one packet timeout ("dirty" state);
* each reply must pass the SDK's checksum/CRC, come from the motor asked, carry exactly the
  number of bytes asked for, and (in the dirty state) not be followed by further bytes;
* a failed attempt is retried with a bounded exponential backoff; then an error names the
  motor, the register and what happened;
* status error bits are decoded by name (Feetech error byte, Dynamixel Hardware_Error_Status);
* the Feetech SDK's module-global byte order is re-asserted before every transaction, so buses
  of different protocols can live in one process;
* bytes are encoded and decoded here with an explicit byte order.

The exceptions are in :mod:`dexhand.robots.bus.errors`, lerobot's template methods routed through
these transactions in :mod:`dexhand.robots.bus.lerobot_hooks`, the two protocol families in
:mod:`dexhand.robots.bus.feetech` and :mod:`dexhand.robots.bus.dynamixel`, and ``make_bus`` in
:mod:`dexhand.robots.bus.factory`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import serial

from dexhand.lerobot_ext import compat
from dexhand.robots.bus.errors import (
    AttemptFailed,
    BadReplyError,
    BusError,
    NoReplyError,
    PortLostError,
    ServoStatusError,
)
from dexhand.robots.bus.protocol import READ, WRITE

logger = logging.getLogger(__name__)

T = TypeVar("T")


@dataclass
class BusOptions:
    """How hard the driver tries before it gives up (see the module docstring)."""

    packet_timeout_ms: float = 50.0  # per transaction, plus the wire time of the reply
    retries: int = 3  # extra attempts after a failure
    backoff_ms: float = 1.0  # first backoff; doubles each retry
    resync_ms: float | None = None  # quiet time that ends a drain (default: the packet timeout)
    guard_ms: float = 2.0  # quiet time required after a reply while the line is dirty
    on_servo_error: str = "raise"  # "raise" | "warn"

    def __post_init__(self) -> None:
        if self.packet_timeout_ms <= 0:
            raise ValueError(f"packet_timeout_ms must be > 0, got {self.packet_timeout_ms}")
        if self.retries < 0:
            raise ValueError(f"retries must be >= 0, got {self.retries}")
        if self.on_servo_error not in ("raise", "warn"):
            raise ValueError(
                f"on_servo_error must be 'raise' or 'warn', got {self.on_servo_error!r}"
            )


@dataclass
class BusStats:
    """Counters: what the checks caught (for tests, benchmarks and logs)."""

    transactions: int = 0
    retries: int = 0
    timeouts: int = 0
    bad_replies: int = 0
    stale_bytes: int = 0
    failures: int = 0
    servo_errors: dict[int, list[str]] = field(default_factory=dict)


class CheckedBusMixin:
    """Checked transactions for a lerobot ``SerialMotorsBus`` (see the module docstring)."""

    options: BusOptions
    stats: BusStats

    def _init_checks(self, options: BusOptions | None) -> None:
        self.options = options or BusOptions()
        self.stats = BusStats()
        self._dirty = False
        timeout = self.options.packet_timeout_ms
        handler = self.port_handler

        def set_packet_timeout(packet_length: int) -> None:  # replaces the SDK's fixed margins
            handler.packet_start_time = handler.getCurrentTime()
            handler.packet_timeout = handler.tx_time_per_byte * (packet_length + 3) + timeout

        handler.setPacketTimeout = set_packet_timeout

    # -- protocol specifics (overridden per family) ----------------------------------------------
    _big_endian = False
    has_sync_read = True  # Feetech protocol 1 (SCS) has none

    def _assert_byte_order(self) -> None:
        pass

    def _rx_packet(self) -> tuple[list[int], int]:
        raise NotImplementedError

    def _parse(self, rx: list[int]) -> tuple[int, int, bytes]:
        """(id, error byte, params) of a status packet."""
        raise NotImplementedError

    def _tx_instruction(self, motor_id: int, inst: int, params: list[int]) -> int:
        raise NotImplementedError

    def _status_flags(self, motor_id: int, error: int) -> list[str]:
        raise NotImplementedError

    def _addr_params(self, addr: int, length: int | None = None) -> list[int]:
        raise NotImplementedError

    # -- bytes --------------------------------------------------------------------------------
    def _to_bytes(self, value: int, length: int) -> list[int]:
        if value < 0 or value >= 1 << (8 * length):
            raise ValueError(f"value {value} does not fit in {length} unsigned bytes")
        return list(int(value).to_bytes(length, "big" if self._big_endian else "little"))

    def _from_bytes(self, data: bytes) -> int:
        return int.from_bytes(data, "big" if self._big_endian else "little")

    # -- register blocks (what the robot reads and writes every tick) ---------------------------
    def _register_span(self, name: str) -> tuple[int, int]:
        """(address, length) of a named register; all servos on one bus share one model."""
        model = next(iter(self.motors.values())).model
        return self.model_ctrl_table[model][name]

    def read_registers(self, names: list[str]) -> dict[str, dict[int, int]]:
        """Named registers of every servo, decoded: one block read (a sync read if possible)."""
        spans = [self._register_span(n) for n in names]
        start = min(a for a, _ in spans)
        length = max(a + n for a, n in spans) - start
        ids = self.ids
        if self.has_sync_read:
            blocks = self.sync_read_block(ids, start, length)
        else:
            blocks = {i: self.read_block(i, start, length) for i in ids}
        out: dict[str, dict[int, int]] = {}
        for name, (addr, n) in zip(names, spans, strict=True):
            raw = {
                i: self._from_bytes(b[addr - start : addr - start + n]) for i, b in blocks.items()
            }
            out[name] = compat.decode_sign(self, name, raw)
        return out

    def write_goal_ticks(self, ticks: dict[int, int]) -> None:
        """Goal positions (servo ID -> ticks) in one sync write."""
        addr, length = self._register_span("Goal_Position")
        encoded = compat.encode_sign(self, "Goal_Position", ticks)
        self.sync_write_block(
            addr, length, {i: self._to_bytes(v, length) for i, v in encoded.items()}
        )

    def name_of(self, motor_id: int) -> str:
        return compat.id_to_name(self, motor_id)

    def _motor_label(self, motor_id: int) -> str:
        name = self._id_to_name_dict.get(motor_id)
        return f"motor {motor_id} ({name})" if name else f"motor {motor_id}"

    # -- the transaction loop -------------------------------------------------------------------
    def _prepare(self) -> None:
        self._assert_byte_order()
        ser = self.port_handler.ser
        if self._dirty:
            self._drain(ser)
        else:
            ser.reset_input_buffer()
        self.port_handler.is_using = False

    def _drain(self, ser: serial.Serial) -> None:
        """Discard input until the line has been quiet for one packet timeout (bounded)."""
        resync = self.options.resync_ms
        quiet_s = (self.options.packet_timeout_ms if resync is None else resync) / 1000.0
        deadline = time.monotonic() + 4 * quiet_s
        last_byte = time.monotonic()
        while time.monotonic() < deadline:
            n = ser.in_waiting
            if n:
                ser.read(n)
                self.stats.stale_bytes += n
                last_byte = time.monotonic()
            elif time.monotonic() - last_byte >= quiet_s:
                break
            else:
                time.sleep(0.0005)
        ser.reset_input_buffer()

    def _check_trailing(self, ser: serial.Serial) -> None:
        """Bytes after the expected replies mean the replies may belong to another request."""
        if self._dirty and self.options.guard_ms > 0:
            time.sleep(self.options.guard_ms / 1000.0)
        if ser.in_waiting:
            raise AttemptFailed("bad", f"{ser.in_waiting} unexpected bytes after the reply")

    def _transact(self, attempt: Callable[[], T], what: str, motor_ids: list[int]) -> T:
        opts = self.options
        last: AttemptFailed | None = None
        self.stats.transactions += 1
        for n_try in range(1 + opts.retries):
            if n_try:
                self.stats.retries += 1
                time.sleep(opts.backoff_ms * (2 ** (n_try - 1)) / 1000.0)
            try:
                self._prepare()
                result = attempt()
                self._check_trailing(self.port_handler.ser)
            except AttemptFailed as err:
                self._dirty = True
                last = err
                if err.kind == "timeout":
                    self.stats.timeouts += 1
                else:
                    self.stats.bad_replies += 1
                logger.debug("%s attempt %d failed: %s", what, n_try + 1, err.reason)
                continue
            except (OSError, serial.SerialException) as err:
                self.stats.failures += 1
                raise PortLostError(f"{what}: serial port '{self.port}' failed: {err}") from err
            finally:
                self.port_handler.is_using = False
            self._dirty = False
            return result
        self.stats.failures += 1
        assert last is not None
        cls = NoReplyError if last.kind == "timeout" else BadReplyError
        raise cls(
            f"{what}: {last.reason} (after {1 + opts.retries} attempts, packet timeout "
            f"{opts.packet_timeout_ms:g} ms, port '{self.port}')"
        )

    def _receive(
        self, motor_id: int, n_params: int, later: tuple[int, ...] = ()
    ) -> tuple[int, bytes]:
        """One status packet from ``motor_id`` with exactly ``n_params`` bytes of data.

        ``later`` are the motors expected to answer after this one in a sync read: a reply from
        one of them means this motor stayed silent.
        """
        rx, comm = self._rx_packet()
        label = self._motor_label(motor_id)
        if comm != self._comm_success:
            if not rx:
                raise AttemptFailed("timeout", f"no reply from {label}")
            raise AttemptFailed("bad", f"corrupted or truncated reply from {label}")
        rid, error, params = self._parse(rx)
        if rid != motor_id:
            if rid in later:
                raise AttemptFailed("timeout", f"no reply from {label} (motor {rid} answered)")
            raise AttemptFailed("bad", f"reply from motor {rid} where {label} was expected")
        if len(params) != n_params:
            raise AttemptFailed(
                "bad", f"reply from {label} has {len(params)} data bytes, expected {n_params}"
            )
        return error, params

    def _handle_status(self, motor_id: int, error: int, what: str) -> None:
        if not error:
            self.stats.servo_errors.pop(motor_id, None)
            return
        flags = self._status_flags(motor_id, error)
        self.stats.servo_errors[motor_id] = flags
        message = f"{what}: {self._motor_label(motor_id)} reports {', '.join(flags)}"
        if self.options.on_servo_error == "raise":
            raise ServoStatusError(message, motor_id, flags)
        logger.warning(message)

    # -- raw block transactions (used by the robot) ---------------------------------------------
    def read_block(self, motor_id: int, addr: int, length: int, what: str = "") -> bytes:
        """Read ``length`` bytes at ``addr`` from one motor, checked."""
        what = what or f"read @{addr}+{length} from {self._motor_label(motor_id)}"

        def attempt() -> tuple[int, bytes]:
            self._send(self._tx_instruction(motor_id, READ, self._addr_params(addr, length)))
            self.port_handler.setPacketTimeout(length + 11)
            return self._receive(motor_id, length)

        error, params = self._transact(attempt, what, [motor_id])
        self._handle_status(motor_id, error, what)
        return params

    def sync_read_block(
        self, motor_ids: list[int], addr: int, length: int, what: str = ""
    ) -> dict[int, bytes]:
        """One sync read of ``length`` bytes at ``addr`` from every motor, checked."""
        what = what or f"sync read @{addr}+{length} from motors {motor_ids}"

        def attempt() -> dict[int, tuple[int, bytes]]:
            compat.setup_sync_reader(self, motor_ids, addr, length)
            self._send(self.sync_reader.txPacket())
            ids = tuple(motor_ids)
            return {id_: self._receive(id_, length, ids[k + 1 :]) for k, id_ in enumerate(ids)}

        replies = self._transact(attempt, what, motor_ids)
        for id_, (error, _) in replies.items():
            self._handle_status(id_, error, what)
        return {id_: params for id_, (_, params) in replies.items()}

    def write_block(self, motor_id: int, addr: int, data: list[int], what: str = "") -> None:
        """Write bytes to one motor and check its status reply."""
        what = what or f"write @{addr} to {self._motor_label(motor_id)}"

        def attempt() -> int:
            self._send(self._tx_instruction(motor_id, WRITE, self._addr_params(addr) + data))
            self.port_handler.setPacketTimeout(11)
            return self._receive(motor_id, 0)[0]

        error = self._transact(attempt, what, [motor_id])
        self._handle_status(motor_id, error, what)

    def sync_write_block(self, addr: int, length: int, ids_data: dict[int, list[int]]) -> None:
        """Broadcast sync write (no reply exists to check; the input is flushed first)."""
        param: list[int] = []
        for id_, data in ids_data.items():
            if len(data) != length:
                raise ValueError(f"motor {id_}: {len(data)} bytes for a {length}-byte register")
            param += [id_, *data]
        self.stats.transactions += 1
        try:
            self._prepare()
            self._dirty = False  # the line was drained; a write-only loop must not keep paying
            comm = self.packet_handler.syncWriteTxOnly(
                self.port_handler, addr, length, param, len(param)
            )
        except (OSError, serial.SerialException) as err:
            raise PortLostError(
                f"sync write @{addr}: serial port '{self.port}' failed: {err}"
            ) from err
        finally:
            self.port_handler.is_using = False
        if comm != self._comm_success:
            raise BusError(
                f"sync write @{addr} to motors {list(ids_data)}: "
                f"{self.packet_handler.getTxRxResult(comm)}"
            )

    def _send(self, comm: int) -> None:
        if comm != self._comm_success:
            raise AttemptFailed("bad", f"could not send: {self.packet_handler.getTxRxResult(comm)}")
