"""Checked transactions, so that lerobot's Feetech and Dynamixel buses never return stale data.

Reason for the length (about 440 lines): the mixin is the one place where lerobot's transaction
methods, the robot's register blocks and SCS's quick first try (beside the read it shortens)
meet the same checks; split, each part would reach into the others' state.

Measured (SPEC §5): when a reply arrives after the packet timeout, its bytes stay in the input
buffer and lerobot's bus hands them to the *next* request as if they were its answer. The
checked buses keep lerobot's classes (calibration helpers, setup-motors, tables) and replace
only the transaction methods (``ping``, ``_read``, ``_write``, ``_sync_read``, ``_sync_write``)
with checked ones:

* each reply must pass its checksum/CRC, come from a motor asked, carry exactly the number of
  bytes asked for, and arrive in the order asked (framing: :mod:`dexhand.robots.bus.frames`);
* a transaction keeps its verified replies and re-asks only the motors that failed (a smaller
  sync read), so one bad reply out of 16 costs one short re-ask, not the whole read; each motor
  has ``1 + retries`` attempts of its own (:mod:`dexhand.robots.bus.exchange`);
* a reply is waited for during the wire time of the transaction (baud rate, bytes out and
  bytes expected back) plus ``timeout_margin_ms``, not a fixed 50 ms; a late reply to the same
  transaction is still taken;
* replies are counted per motor: after a failed transaction its late replies may still come,
  and one reply too many means the line is out of step (SPEC §5), so the read starts over;
* a status error is checked again on the next attempt (transient flags pass, persistent ones
  raise, by name: Feetech error byte, Dynamixel Hardware_Error_Status);
* every failed attempt counts per motor in ``BusStats.per_motor``;
* the Feetech SDK's module-global byte order is re-asserted before every transaction, so buses
  of different protocols can live in one process; bytes are encoded here with an explicit order.

The line itself (deadlines, drains, lost port) is :mod:`dexhand.robots.bus.transport`, the reply
framing :mod:`dexhand.robots.bus.frames`, the exceptions :mod:`dexhand.robots.bus.errors`,
lerobot's template methods :mod:`dexhand.robots.bus.lerobot_hooks`, the two protocol families
:mod:`dexhand.robots.bus.feetech` and :mod:`dexhand.robots.bus.dynamixel`, and ``make_bus``
:mod:`dexhand.robots.bus.factory`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from dexhand import lerobot_compat as compat
from dexhand.robots.bus.errors import AttemptFailed, BusError, PortLostError, ServoStatusError
from dexhand.robots.bus.exchange import Exchange, Reply
from dexhand.robots.bus.frames import Frame
from dexhand.robots.bus.protocol import READ, WRITE
from dexhand.robots.bus.transport import SerialLine

logger = logging.getLogger(__name__)


@dataclass
class BusOptions:
    """How hard the driver tries before it gives up (see the module docstring)."""

    # Slack over a transaction's wire time: USB-serial latency (an FTDI adapter's default
    # latency timer is 16 ms; 1-2 ms for CH34x or latency_timer=1) and servo return delays.
    timeout_margin_ms: float = 20.0
    retries: int = 5  # extra attempts per motor after a failed reply
    # Quiet time that ends a late window or a drain (default: half the margin); it doubles
    # after each late window that ends with replies still missing in the same transaction.
    resync_ms: float | None = None
    guard_ms: float = 1.0  # quiet time required after the replies while the line is suspect
    on_servo_error: str = "raise"  # "raise" | "warn" | "keep" (flags in stats only: relax.py)

    def __post_init__(self) -> None:
        if not self.timeout_margin_ms > 0:
            raise ValueError(f"timeout_margin_ms must be > 0, got {self.timeout_margin_ms}")
        if self.retries < 0:
            raise ValueError(f"retries must be >= 0, got {self.retries}")
        if self.resync_ms is not None and not self.resync_ms > 0:
            raise ValueError(f"resync_ms must be > 0, got {self.resync_ms}")
        if self.on_servo_error not in ("raise", "warn", "keep"):
            raise ValueError(
                f"on_servo_error must be 'raise', 'warn' or 'keep', got {self.on_servo_error!r}"
            )

    @property
    def resync_s(self) -> float:
        return (self.timeout_margin_ms / 2 if self.resync_ms is None else self.resync_ms) / 1000.0


@dataclass
class MotorErrors:
    """What went wrong with one motor's replies (failed attempts, recovered or not)."""

    timeouts: int = 0
    bad_replies: int = 0
    status_errors: int = 0


@dataclass
class BusStats:
    """Counters: what the checks caught (for tests, benchmarks and logs)."""

    transactions: int = 0
    retries: int = 0  # re-ask rounds
    timeouts: int = 0
    bad_replies: int = 0
    status_errors: int = 0
    stale_bytes: int = 0
    late_taken: int = 0  # SCS observation reads: a first try's late reply used as its answer
    failures: int = 0  # transactions that raised
    servo_errors: dict[int, list[str]] = field(default_factory=dict)  # latest flags per motor
    per_motor: dict[int, MotorErrors] = field(default_factory=dict)

    def count(self, motor_id: int, kind: str) -> None:
        """One failed attempt of ``motor_id``: kind 'timeout', 'bad' or 'status'."""
        motor = self.per_motor.setdefault(motor_id, MotorErrors())
        if kind == "timeout":
            self.timeouts += 1
            motor.timeouts += 1
        elif kind == "status":
            self.status_errors += 1
            motor.status_errors += 1
        else:
            self.bad_replies += 1
            motor.bad_replies += 1


class CheckedBusMixin:
    """Checked transactions for a lerobot ``SerialMotorsBus`` (see the module docstring)."""

    options: BusOptions
    stats: BusStats

    def _init_checks(self, options: BusOptions | None) -> None:
        self.options = options or BusOptions()
        self.stats = BusStats()
        self._suspect = False  # replies of an earlier transaction may still arrive
        self._strays: dict[int, int] = {}  # carried replies per motor (exchange.py)
        self._awaiting: dict[int, int] = {}  # first tries given up: motor -> reply size
        self._late_answers: dict[int, tuple[int, bytes]] = {}  # their late replies, kept
        self._behind: dict[int, int] = {}  # motor -> replies given up on that it may still send
        self.line = SerialLine(self.port_handler, self.port)
        self._tx_bytes = 0

        def write_port(packet: list[int]) -> int:  # the wire time of a request needs its size
            self._tx_bytes = len(packet)
            return self.line.write(packet)

        self.port_handler.writePort = write_port

    # -- protocol specifics (overridden per family) ----------------------------------------------
    _big_endian = False
    has_sync_read = True  # Feetech protocol 1 (SCS) has none
    _status_overhead = 6  # bytes of a status packet around its data
    _ping_reply_bytes = 0  # data bytes of a ping's reply (Dynamixel: model number, firmware)

    def _assert_byte_order(self) -> None:
        pass

    def _take_status(self, buf: bytearray) -> Frame | str | None:
        raise NotImplementedError

    def _tx_instruction(self, motor_id: int, inst: int, params: list[int]) -> int:
        raise NotImplementedError

    def _status_flags(self, motor_id: int, error: int) -> list[str]:
        raise NotImplementedError

    def _transient_status(self, error: int) -> bool:
        """Whether a status error reports a condition worth re-checking (not a refused command)."""
        return True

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
            blocks = self._read_each(ids, start, length)
        out: dict[str, dict[int, int]] = {}
        for name, (addr, n) in zip(names, spans, strict=True):
            lo = addr - start
            raw = {i: self._from_bytes(b[lo : lo + n]) for i, b in blocks.items()}
            out[name] = compat.decode_sign(self, name, raw)
        return out

    def _read_each(self, ids: list[int], addr: int, length: int) -> dict[int, bytes]:
        """One read per motor (no sync read), in two passes: a motor that fails its first try
        is asked again after the others, with all its attempts, without waiting out its late
        window: its late reply answers the same read (see :mod:`dexhand.robots.bus.exchange`)."""
        blocks: dict[int, bytes] = {}
        self._awaiting.clear()
        self._late_answers.clear()
        for i in ids:
            try:
                blocks[i] = self.read_block(i, addr, length, first_try=True)
            except PortLostError:
                raise
            except (BusError, ServoStatusError):
                pass  # asked again below
        for i in ids:
            late = self._late_answers.pop(i, None)
            if i not in blocks and late is not None and not late[0]:
                self.stats.late_taken += 1
                blocks[i] = late[1]  # its first try's reply, late, to this same read
            elif i not in blocks:
                blocks[i] = self.read_block(i, addr, length, second_try=True)
        self._awaiting.clear()
        self._late_answers.clear()
        return {i: blocks[i] for i in ids}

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

    # -- the transaction (rounds: dexhand.robots.bus.exchange) ----------------------------------
    def _exchange(
        self,
        what: str,
        motor_ids: list[int],
        n_params: int,
        send: Callable[[list[int]], None],
        check_status: bool = True,
        first_try: bool = False,
        second_try: bool = False,
        sent: float | None = None,
    ) -> dict[int, Reply]:
        """Replies of ``motor_ids`` (``send(ids)`` transmits the request for those motors);
        ``first_try``: one attempt, no late window (a failure is not counted: it is retried);
        ``second_try``: its retry, which takes the first try's late reply as an answer too;
        ``sent``: the first request went out then already (:meth:`_quick_first_try`)."""
        self.stats.transactions += 1
        try:
            with self.line.guard(what):
                exchange = Exchange(
                    self,
                    what,
                    motor_ids,
                    n_params,
                    send,
                    check_status,
                    first_try,
                    second_try,
                    sent,
                )
                return exchange.run()
        except (BusError, ServoStatusError):
            self.stats.failures += 0 if first_try else 1
            raise

    def _handle_status(self, motor_id: int, error: int, what: str) -> None:
        if not error:
            if self.stats.servo_errors:
                self.stats.servo_errors.pop(motor_id, None)
            return
        flags = self._status_flags(motor_id, error)
        self.stats.servo_errors[motor_id] = flags
        message = f"{what}: {self._motor_label(motor_id)} reports {', '.join(flags)}"
        if self.options.on_servo_error == "raise":
            raise ServoStatusError(message, motor_id, flags)
        if self.options.on_servo_error == "warn":
            logger.warning(message)

    # -- raw block transactions (used by the robot) ---------------------------------------------
    def _single(
        self,
        what: str,
        motor_id: int,
        inst: int,
        params: list[int],
        n_back: int,
        first_try: bool = False,
        second_try: bool = False,
        sent: float | None = None,
    ) -> Reply:
        def send(_ids: list[int]) -> None:
            self._send(self._tx_instruction(motor_id, inst, params))

        replies = self._exchange(what, [motor_id], n_back, send, True, first_try, second_try, sent)
        return replies[motor_id]

    def read_block(
        self,
        motor_id: int,
        addr: int,
        length: int,
        what: str = "",
        first_try: bool = False,
        second_try: bool = False,
    ) -> bytes:
        """Read ``length`` bytes at ``addr`` from one motor, checked (``first_try`` /
        ``second_try``: the two passes of :meth:`_read_each`, see
        :mod:`dexhand.robots.bus.exchange`)."""
        params = self._addr_params(addr, length)
        sent: float | None = None
        if first_try and self._in_step_for(motor_id):
            data, sent = self._quick_first_try(motor_id, params, length)
            if data is not None:
                return data
        what = what or f"read @{addr}+{length} from {self._motor_label(motor_id)}"
        error, data = self._single(
            what, motor_id, READ, params, length, first_try, second_try, sent
        )
        self._handle_status(motor_id, error, what)
        return data

    def _in_step_for(self, motor_id: int) -> bool:
        """Whether a read of ``motor_id`` can be quick: the line is not suspect and the motor
        owes nothing (other motors may: their replies are told apart by ID)."""
        return not (
            self._suspect or self.line.buf or motor_id in self._strays or motor_id in self._behind
        )

    def _quick_first_try(
        self, motor_id: int, params: list[int], length: int
    ) -> tuple[bytes | None, float | None]:
        """A first try on a line in step for its motor (:meth:`_in_step_for`), without an
        :class:`Exchange`: send, wait for one reply's bytes, take them if they are exactly one
        verified reply of this motor with no status error and nothing after them (a carried
        reply of another motor among them makes them something else): ``(data, sent)``.
        Anything else returns no data, with the bytes left in the buffer and the send time
        (None: not sent), for the exchange to take over as if it had sent the request itself
        (its checks, carrying and retries unchanged).

        Why: the exchange's bookkeeping cost SCS (16 one-motor reads per observation) about
        15 us per read beyond lerobot's own read, measured with replies pre-written.
        """
        line = self.line
        with line.guard(f"read from motor {motor_id}"):
            self._assert_byte_order()
            if self._strays and line.has_input():
                return None, None  # a carried reply came: the exchange takes it first
            if not self._strays:  # else a carried reply may still come: it is not flushed
                line.flush()
            self.port_handler.is_using = False
            try:
                self._send(self._tx_instruction(motor_id, READ, params))
            except AttemptFailed:
                return None, None  # the exchange sends it again, and fails as it should
            finally:
                self.port_handler.is_using = False
            sent = time.monotonic()
            n_back = self._status_overhead + length
            wire_s = line.wire_ms(self._tx_bytes + n_back) / 1000.0
            deadline = sent + wire_s + self.options.timeout_margin_ms / 1000.0
            buf = line.buf
            while len(buf) < n_back and line.wait(deadline):
                pass
            if len(buf) != n_back or line._read_available():
                return None, sent  # nothing by the deadline, part of a reply, or more than one
            raw = bytes(buf)
            frame = self._take_status(buf)
            if not (
                isinstance(frame, tuple)
                and frame[0] == motor_id
                and not frame[1]
                and len(frame[2]) == length
            ):
                buf[:] = raw
                return None, sent
            line.note_reply_lag(time.monotonic() - sent - wire_s)
        self.stats.transactions += 1
        if self.stats.servo_errors:
            self.stats.servo_errors.pop(motor_id, None)
        return frame[2], sent

    def sync_read_block(
        self, motor_ids: list[int], addr: int, length: int, what: str = ""
    ) -> dict[int, bytes]:
        """One sync read of ``length`` bytes at ``addr`` from every motor, checked."""
        what = what or f"sync read @{addr}+{length} from motors {motor_ids}"

        def send(ids: list[int]) -> None:
            compat.setup_sync_reader(self, ids, addr, length)
            self._send(self.sync_reader.txPacket())

        replies = self._exchange(what, list(motor_ids), length, send)
        for id_ in motor_ids:
            self._handle_status(id_, replies[id_][0], what)
        return {id_: replies[id_][1] for id_ in motor_ids}

    def write_block(self, motor_id: int, addr: int, data: list[int], what: str = "") -> None:
        """Write bytes to one motor and check its status reply."""
        what = what or f"write @{addr} to {self._motor_label(motor_id)}"
        error, _ = self._single(what, motor_id, WRITE, self._addr_params(addr) + data, 0)
        self._handle_status(motor_id, error, what)

    def sync_write_block(self, addr: int, length: int, ids_data: dict[int, list[int]]) -> None:
        """Broadcast sync write (no reply exists to check; the input is flushed first)."""
        param: list[int] = []
        for id_, data in ids_data.items():
            if len(data) != length:
                raise ValueError(f"motor {id_}: {len(data)} bytes for a {length}-byte register")
            param += [id_, *data]
        what = f"sync write @{addr}"
        self.stats.transactions += 1
        with self.line.guard(what):
            try:
                self._assert_byte_order()
                self.line.flush()
                self.port_handler.is_using = False
                comm = self.packet_handler.syncWriteTxOnly(
                    self.port_handler, addr, length, param, len(param)
                )
            finally:
                self.port_handler.is_using = False
        if comm != self._comm_success:
            raise BusError(
                f"{what} to motors {list(ids_data)}: {self.packet_handler.getTxRxResult(comm)}"
            )

    def _send(self, comm: int) -> None:
        if comm != self._comm_success:
            raise AttemptFailed("bad", f"could not send: {self.packet_handler.getTxRxResult(comm)}")
