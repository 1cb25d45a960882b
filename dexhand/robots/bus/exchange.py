"""One checked transaction over one or more motors: rounds, owed replies, late windows, attempts.

Reason for the length (about 480 lines): one state machine, whose rounds, late windows, carried
replies and resync all read and write the same per-motor counts of owed replies.

An exchange asks every motor for the same thing (a sync read, or one read/write/ping) until
each motor has answered with a verified reply or used up its ``1 + retries`` attempts:

* a round sends one request for the motors still pending and reads their replies in the order
  asked, until the wire time of the request and replies plus ``timeout_margin_ms``; a reply
  from a motor further down the list means the ones before it stayed silent;
* verified replies are kept: the next round re-asks only the motors that failed;
* after the deadline the round keeps listening while replies still arrive (a *late window*
  that ends after ``resync_ms`` of silence, twice as long after each window that ended with
  replies missing, up to 16 times, plus the latency the line's prompt replies showed: a late
  reply comes that much later too): a late reply to a request of this exchange is as good as a
  prompt one (same registers, asked after the exchange began), and a servo that keeps answering
  late is not asked again while its answer may still be on the wire;
* every reply is counted against the replies owed per motor: a reply from a motor not asked,
  one too many, or one of the wrong size means bytes of an earlier transaction are on the
  line; then everything this exchange received is dropped, the line drained, and the
  exchange starts over;
* after an earlier transaction failed, its late replies may still come (SPEC §5: they would
  pass for answers to the next request); the first round then accepts its replies only once
  its whole timeout has passed with not one reply too many. Within an exchange, a round that
  follows a timeout waits ``guard_ms`` after its replies for the same reason.

One-motor transactions (every read on SCS, which has no sync read; pings; writes) do not wait
out that guard: the motor's owed replies are *carried* (``bus._strays``, a count per motor).
A later transaction of other motors that receives one of them knows it by its ID and drops
it, however late it comes; one that asks the same motor first takes what has already arrived
and counts the motor *behind* by the rest (below) instead of waiting for them. The other
motors need not wait: an SCS observation asks 15 other motors first. A reply cut short in a
one-motor round is not waited for in a late window either (its motor has answered; the rest of
a reply does not follow the deadline).

A *first try* (``first_try=True``: the first pass of an SCS observation, see
``CheckedBusMixin._read_each``) asks once and gives up at the deadline without a late window:
the motor's owed reply is carried, so the other motors are asked while it may still come, and
the motor is asked again after them. That *second try* (``second_try=True``) asks at once: the
reply still owed answers the same registers of the same read, so it is as good as the re-ask's
own; whichever comes first is taken, and what is owed then is carried. When the first try's
reply came late while another motor was asked, that transaction keeps it
(``bus._late_answers``: only for a motor whose first try gave up, ``bus._awaiting``, and of the
read's size) and the second try is not needed.

On a line in step for its motor (not suspect, the motor owes nothing; replies other motors owe
are told apart by ID) a first try does without an exchange: ``CheckedBusMixin._quick_first_try``
takes exactly one verified, error-free reply of its motor and nothing else; anything else it
leaves in the buffer and hands over (``sent``) to an exchange that goes on as if it had sent the
request itself.

A reply that is owed and stops being waited for (lost, or later than every window: the guard
gave up on it, or a carried reply had not come when its motor was asked again) puts its motor
*behind* (``bus._behind``). A servo answers in order, so the next transaction that asks that
motor first pings it and drops whatever the motor sends before the ping's answer (a different
size from any data reply on Feetech; three bytes on Dynamixel); a reply of a motor that is
behind, seen in another motor's transaction or before this one's request, is dropped and
counted off (counted off to zero, the motor needs no ping). Without it a reply later than every
window was taken for the answer to the next read of another register of the same size (at 5 %
replies 80 ms late, one servo's firmware-major byte was read as its firmware-minor); waiting
for a carried reply instead of the ping cost SCS 3 ms per lost reply.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from dexhand.robots.bus.errors import AttemptFailed, BadReplyError, NoReplyError, ServoStatusError
from dexhand.robots.bus.frames import CORRUPT
from dexhand.robots.bus.protocol import PING

Reply = tuple[int, bytes]  # (error byte, data)
MAX_PATIENCE = 16  # the longest late window, in resync_ms


class OutOfStep(Exception):
    """Bytes on the line that no request of this exchange explains."""


class Exchange:
    """The state of one checked transaction (see the module docstring)."""

    def __init__(
        self,
        bus: Any,
        what: str,
        motor_ids: list[int],
        n_params: int,
        send: Callable[[list[int]], None],
        check_status: bool = True,
        first_try: bool = False,
        second_try: bool = False,
        sent: float | None = None,
    ):
        self.bus = bus
        self.first_try = first_try and len(motor_ids) == 1
        self.second_try = second_try and len(motor_ids) == 1
        self.what = what
        self.ids = list(motor_ids)
        self.n_params = n_params
        self.send = send
        self.retry_status = check_status and bus.options.on_servo_error == "raise"
        self.got: dict[int, Reply] = {}
        self.attempts = dict.fromkeys(self.ids, 0)
        self.last: dict[int, AttemptFailed] = {}
        self.owed = dict.fromkeys(self.ids, 0)  # replies asked for and not seen yet
        self.foreign = bus._suspect  # late replies of an earlier transaction may still come
        # Replies owed by earlier one-motor transactions, per motor: known by ID and count, not
        # by a clock; a motor is behind by those not seen when it is asked next (``_start``).
        self.strays: dict[int, int] = {i: n for i, n in bus._strays.items() if n > 0}
        self._carry = False  # this transaction's owed replies are carried, not guarded
        if self.second_try and self.ids[0] in self.strays:  # the first try's reply answers too
            self.owed[self.ids[0]] += self.strays.pop(self.ids[0])
        self._charged: set[int] = set()
        self._patience = 1  # the late window, in resync_ms
        self._first_due: float | None = None  # when the first reply of the round is due
        # The first round's request went out at ``sent`` already (a quick first try that met
        # something irregular hands over here: ``CheckedBusMixin._quick_first_try``).
        self._sent = sent

    # -- the rounds ------------------------------------------------------------------------------
    def run(self) -> dict[int, Reply]:
        try:
            got = self._run()
        except (NoReplyError, BadReplyError, ServoStatusError):
            if self.first_try and not self.foreign:  # gave up in step: hand over as on success
                self._hand_over()
            else:
                self.bus._suspect = True
            raise
        except BaseException:
            self.bus._suspect = True
            raise
        self._hand_over()
        return got

    def _hand_over(self) -> None:
        """Tell the next transaction what may still come: carried replies or a suspect line."""
        bus, owed = self.bus, {i: n for i, n in self.owed.items() if n > 0}
        strays = {i: n for i, n in self.strays.items() if n > 0 and i not in self.ids}
        if self._carry and not self.foreign:
            strays.update(owed)
            bus._suspect = False
        else:
            bus._suspect = self.foreign or bool(owed)
            for i, n in owed.items():
                self._fall_behind(i, n)
        bus._strays = strays

    def _fall_behind(self, motor_id: int, n: int) -> None:
        """``motor_id`` may still send ``n`` replies nobody waits for (module docstring)."""
        self.bus._behind[motor_id] = self.bus._behind.get(motor_id, 0) + n

    def _run(self) -> dict[int, Reply]:
        bus, retries = self.bus, 0 if self.first_try else self.bus.options.retries
        max_rounds = 4 * (1 + retries)
        if self._sent is None:
            self._start(drain=False)  # else the quick try started in step, its reply in buf
        for n_round in range(max_rounds):
            pending = [i for i in self.ids if i not in self.got]
            if not pending:
                return self.got
            if n_round:
                bus.stats.retries += 1
            try:
                self._round(pending)
            except OutOfStep as err:
                self._restart(str(err))
                continue
            left = [i for i in self.ids if i not in self.got]
            exhausted = [i for i in left if self.attempts[i] > retries]
            if exhausted:
                raise self._give_up(exhausted)
        if len(self.got) == len(self.ids):
            return self.got
        raise BadReplyError(f"{self.what}: the line kept falling out of step ({max_rounds} rounds)")

    def _start(self, drain: bool) -> None:
        """Flush the line; drain it (wait for quiet) when replies of earlier requests may come."""
        bus = self.bus
        bus._assert_byte_order()
        if self.strays and not (drain or self.foreign):
            self._settle()  # carried replies already in: take them, not flush
        # What this transaction's motors still owe is not waited for: they are behind, pinged
        # below (one round trip; waiting out a carried time cost SCS 3 ms per lost reply).
        for id_ in self.ids:
            left = self.strays.pop(id_, 0)
            if left > 0:
                self._fall_behind(id_, left)
        if drain or self.foreign:
            quiet = bus.options.resync_s * self._patience
            bus.stats.stale_bytes += bus.line.drain(quiet, 4 * quiet)
        else:
            bus.line.flush()
        bus.port_handler.is_using = False
        for id_ in self.ids if bus._behind else ():  # nothing to do after no fault
            if id_ in bus._behind:
                self._resync(id_)

    def _resync(self, motor_id: int) -> None:
        """Ping a motor that is behind and drop what it sends before the answer (in order).

        Each ping waits twice as long as the last (the stale replies may queue ahead of it);
        after ``1 + retries`` pings the motor counts as silent.
        """
        bus = self.bus
        size = bus._ping_reply_bytes
        for n_ping in range(1 + bus.options.retries):
            try:
                bus._send(bus._tx_instruction(motor_id, PING, []))
            except AttemptFailed:
                continue
            finally:
                bus.port_handler.is_using = False
            wire = bus.line.wire_ms(bus._tx_bytes + bus._status_overhead + size)
            wait = (wire + bus.options.timeout_margin_ms) / 1000.0 * 2**n_ping
            deadline = time.monotonic() + wait
            while (frame := bus.line.next_frame(bus._take_status, deadline)) is not None:
                if frame == CORRUPT:
                    continue
                rid, error, params = frame
                if rid == motor_id and len(params) == size:  # in order again ...
                    bus._behind.pop(motor_id, None)
                    self._drop_pings(motor_id, n_ping, wire)  # ... once the other pings answer
                    return
                if rid == motor_id or self._absorb(rid, error, params):
                    bus.stats.stale_bytes += bus._status_overhead + len(params)
                else:
                    self.foreign = True  # another motor's bytes: the rounds take care
            bus.stats.count(motor_id, "timeout")
        raise NoReplyError(
            f"{self.what}: {bus._motor_label(motor_id)} answered none of "
            f"{1 + bus.options.retries} pings sent to drop the replies it still owed "
            f"(port '{bus.port}')"
        )

    def _settle(self) -> None:
        """Carried replies already received: take them (dropped, or kept as a first try's
        answer); anything else makes the line suspect."""
        bus, now = self.bus, time.monotonic()
        while True:
            frame = bus.line.next_frame(bus._take_status, now)
            if frame is None:
                break
            if frame == CORRUPT or not self._absorb(*frame):
                self.foreign = True
        if bus.line.buf:
            self.foreign = True

    def _restart(self, reason: str) -> None:
        """Unexplained bytes: nothing received so far can be trusted; what is owed still is.

        The line gets more time to fall quiet each time (a line this busy is congested: asking
        again at once would only add to it).
        """
        self.bus.stats.bad_replies += 1
        self.got.clear()
        for id_ in self.ids:
            self.last.setdefault(id_, AttemptFailed("bad", reason))
        self.foreign = True
        self._patience = min(2 * self._patience, MAX_PATIENCE)
        self._start(drain=True)

    def _round(self, pending: list[int]) -> None:
        bus = self.bus
        # In step: nothing asked earlier can still come, so replies come in the order asked.
        in_step = not self.foreign and not any(self.owed.values())
        sent, self._sent = self._sent, None
        if sent is None:
            sent = self._send_round(pending)
        for id_ in pending:
            self.owed[id_] += 1
        n_back = len(pending) * (bus._status_overhead + self.n_params)
        wire = bus.line.wire_ms(bus._tx_bytes + n_back)
        deadline = sent + (wire + bus.options.timeout_margin_ms) / 1000.0
        # when the first reply is due: what it comes later than that, a late reply comes later
        self._first_due = sent + bus.line.wire_ms(bus._tx_bytes + n_back // len(pending)) / 1e3
        queue = list(pending)
        self._charged = set()
        if not self._collect(queue, deadline, in_step):
            if self._ask_again_at_once():
                self._drop_cut_reply()
                self._carry = self.first_try
                return
            if self.first_try and not self.foreign:  # given up: carry what it owes instead
                self._carry = True
                bus._awaiting[self.ids[0]] = self.n_params
                return
            if not self._collect(queue, None, in_step):
                self._patience = min(2 * self._patience, MAX_PATIENCE)
                return  # waited out: the motors left are asked again
        guard = bus.options.guard_ms / 1000.0
        if self.foreign:  # an earlier transaction's reply would pass for one of these
            self._guard(max(deadline, time.monotonic() + guard))
        elif not in_step and len(self.ids) == 1:
            self._carry = True  # its owed replies go to the next transactions (module doc)
        elif not in_step or bus.line.has_input():
            self._guard(time.monotonic() + guard)

    def _send_round(self, pending: list[int]) -> float:
        """Send the round's request (what is left in the buffer is at most a broken frame of
        the last round: dropped); the time it went out."""
        bus = self.bus
        bus.stats.stale_bytes += len(bus.line.buf)
        bus.line.buf.clear()
        try:
            self.send(pending)
        except AttemptFailed as err:  # the request could not be sent
            raise OutOfStep(err.reason) from err
        finally:
            bus.port_handler.is_using = False
        return time.monotonic()

    def _ask_again_at_once(self) -> bool:
        """Whether a one-motor round that failed at its deadline re-asks without a late window:
        part of a reply is in the buffer, so its motor answered and was cut short.

        Not for a silent motor: re-asked at once, its late reply and the re-ask's may both
        still come, the second beyond any window this transaction could carry it for (at 20 %
        late replies, one motor's firmware-major reply was read as its firmware-minor).
        """
        return len(self.ids) == 1 and not self.foreign and bool(self.bus.line.buf)

    def _drop_cut_reply(self) -> None:
        """The one motor answered, cut short: nothing more of that reply follows, so its bytes
        go and it is owed no longer (left in the buffer, they made the next motor's read wait
        out a drain and its whole timeout: SCS at 5 % cut replies ran at 70 Hz)."""
        bus = self.bus
        bus.stats.stale_bytes += len(bus.line.buf)
        bus.line.buf.clear()
        self.owed[self.ids[0]] = max(0, self.owed[self.ids[0]] - 1)

    def _collect(self, queue: list[int], deadline: float | None, in_step: bool) -> bool:
        """Replies until ``queue`` is empty (True) or a deadline (False).

        ``deadline`` None is the late window: it ends after ``resync_ms`` without a reply.
        """
        bus = self.bus
        late = deadline is None
        quiet = bus.options.resync_s * self._patience
        if deadline is None:
            quiet += bus.line.reply_lag_s  # the servo's clock started that much later too
            deadline = time.monotonic() + quiet
        corrupt = False  # a corrupted frame since the last good one
        while queue:
            frame = bus.line.next_frame(bus._take_status, deadline)
            if frame is None:
                bad = corrupt or bool(bus.line.buf)
                word = "corrupted or truncated" if bad else "no"
                self._charge(queue[0], "bad" if bad else "timeout", f"{word} reply from")
                return False
            if frame == CORRUPT:
                corrupt = True
                if len(queue) == 1 and in_step:  # the one reply still expected came broken
                    self._charge(queue[0], "bad", "corrupted reply from")
                    self.owed[queue.pop(0)] -= 1
                    bus.line.buf.clear()  # the rest of it
                    return True
                continue
            rid = self._accept(*frame)
            if self._first_due is not None and rid is not None:
                bus.line.note_reply_lag(time.monotonic() - self._first_due)
                self._first_due = None
            if rid in queue:
                k = queue.index(rid) if in_step else 0
                for skipped in queue[:k]:
                    kind, word = ("bad", "corrupted") if corrupt else ("timeout", "no")
                    self._charge(skipped, kind, f"{word} reply (motor {rid} answered next) from")
                    self.owed[skipped] -= 1  # its turn passed: that reply will not come
                del queue[:k]
                queue.remove(rid)
            corrupt = False
            if late:
                deadline = time.monotonic() + quiet
        return True

    def _guard(self, until: float) -> None:
        """All replies in: account for anything that follows them until ``until``."""
        bus = self.bus
        quiet = True
        while True:
            frame = bus.line.next_frame(bus._take_status, until)
            if frame is None:
                break
            if frame == CORRUPT:
                raise OutOfStep("corrupted bytes after the replies")
            self._accept(*frame)
            quiet = False
        if bus.line.buf:
            raise OutOfStep(f"{len(bus.line.buf)} unexpected bytes after the replies")
        if quiet or not any(self.owed.values()):
            # What is still owed was waited out (late window, then this guard): its motors are
            # behind, so a reply even later is dropped before their next request's answer.
            for i, n in self.owed.items():
                if n > 0:
                    self._fall_behind(i, n)
            self.owed = dict.fromkeys(self.ids, 0)
            self.foreign = False

    # -- one reply ----------------------------------------------------------------------------
    def _drop_pings(self, motor_id: int, n: int, wire_ms: float) -> None:
        """The answers to the ``n`` earlier pings of a resync follow in order: drop them (the
        motor is behind by those that do not come within a timeout each)."""
        bus, size = self.bus, self.bus._ping_reply_bytes
        wait = (wire_ms + bus.options.timeout_margin_ms) / 1000.0
        while n > 0:
            frame = bus.line.next_frame(bus._take_status, time.monotonic() + wait)
            if frame is None:
                self._fall_behind(motor_id, n)
                return
            if frame == CORRUPT:
                continue
            rid, error, params = frame
            if rid == motor_id:
                n -= len(params) == size
                bus.stats.stale_bytes += bus._status_overhead + len(params)
            elif not self._absorb(rid, error, params):
                self.foreign = True

    def _absorb(self, rid: int, error: int, params: bytes) -> bool:
        """Whether a frame from ``rid`` is a reply that an earlier transaction carried (it is
        dropped then: its data belongs to that transaction's request; kept for a first try that
        gave up, see the module docstring)."""
        bus, owed = self.bus, self.strays.get(rid, 0)
        if owed <= 0:
            # Before this transaction's request (the only time a motor it asks gets here) a
            # reply of a motor that is behind is one it owed: counted off, it may need no ping.
            behind = bus._behind.get(rid, 0)
            if not behind:
                return False
            if behind > 1:  # one of the replies it owed from before: counted off
                bus._behind[rid] = behind - 1
            else:
                del bus._behind[rid]
            bus.stats.stale_bytes += bus._status_overhead + len(params)
            return True
        self.strays[rid] = owed - 1
        awaited = bus._awaiting.pop(rid, None)
        if awaited is not None and len(params) == awaited and owed == 1:
            bus._late_answers[rid] = (error, params)
        else:
            bus.stats.stale_bytes += bus._status_overhead + len(params)
        return True

    def _accept(self, rid: int, error: int, params: bytes) -> int | None:
        label = self.bus._motor_label
        if rid not in self.owed:
            if self._absorb(rid, error, params):
                return None
            raise OutOfStep(f"reply from motor {rid}, which this transaction did not ask")
        if self.owed[rid] <= 0:
            raise OutOfStep(f"one reply too many from {label(rid)}")
        if len(params) != self.n_params:
            raise OutOfStep(
                f"reply from {label(rid)} has {len(params)} data bytes, expected {self.n_params}"
            )
        self.owed[rid] -= 1
        if rid in self.got:
            return rid  # a late duplicate of a reply already taken
        if error and self.retry_status and self.bus._transient_status(error):
            self._charge(rid, "status", "status error from", error)
        else:
            self.got[rid] = (error, params)
        return rid

    def _charge(self, motor_id: int, kind: str, words: str, error: int = 0) -> None:
        """One failed attempt of ``motor_id`` (at most one per round)."""
        if motor_id in self._charged:
            return
        self._charged.add(motor_id)
        self.bus.stats.count(motor_id, kind)
        self.attempts[motor_id] += 1
        self.last[motor_id] = AttemptFailed(
            kind, f"{words} {self.bus._motor_label(motor_id)}", error
        )

    def _give_up(self, motor_ids: list[int]) -> Exception:
        bus = self.bus
        first = motor_ids[0]
        failure = self.last[first]
        attempts = 1 + bus.options.retries
        if failure.kind == "status":
            flags = bus._status_flags(first, failure.error)
            bus.stats.servo_errors[first] = flags
            message = f"{self.what}: {bus._motor_label(first)} reports {', '.join(flags)}"
            return ServoStatusError(f"{message} (on {attempts} replies in a row)", first, flags)
        also = ""
        if len(motor_ids) > 1:
            also = "; also failed: " + ", ".join(bus._motor_label(i) for i in motor_ids[1:])
        cls = NoReplyError if failure.kind == "timeout" else BadReplyError
        return cls(
            f"{self.what}: {failure.reason} (after {attempts} attempts, timeout = wire time + "
            f"{bus.options.timeout_margin_ms:g} ms, port '{bus.port}'){also}"
        )
