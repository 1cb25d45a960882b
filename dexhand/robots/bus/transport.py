"""The serial line under the checked bus: wire time, reads to a deadline, drains, the lost port.

Reads wait in ``select`` until bytes arrive or the transaction's deadline passes (the SDKs spin
on non-blocking reads for the whole timeout, which burns the CPU that the servo emulator or
other processes need). Every OS-level failure of the port, including ``termios.error`` (not an
``OSError``: raised by ``tcflush``/``tcdrain`` on a port whose device is gone), becomes
:class:`PortLostError` naming the port; once lost, every later call raises it at once, without
touching the dead descriptor.
"""

from __future__ import annotations

import os
import select
import termios
import time
from collections.abc import Iterator
from contextlib import contextmanager

import serial

from dexhand.robots.bus.errors import BusError, PortLostError
from dexhand.robots.bus.frames import Frame, Parser

BITS_PER_BYTE = 10  # start bit, 8 data bits, stop bit
SPIN_MAX_S = 0.0003  # replies usually slower than this are waited for in select only
WRITE_TIMEOUT_S = 1.0  # a port that takes no bytes for this long is lost
PORT_ERRORS = (OSError, serial.SerialException, termios.error)


def wire_ms(n_bytes: int, baudrate: int) -> float:
    """Milliseconds that ``n_bytes`` take on a serial line at ``baudrate``."""
    return n_bytes * BITS_PER_BYTE * 1000.0 / baudrate


class SerialLine:
    """The port of one bus: its input buffer, its deadlines and its lost state."""

    def __init__(self, handler, port: str):
        self.handler = handler  # the SDK's PortHandler (it owns the pyserial object)
        self.port = port
        self.buf = bytearray()
        self.lost: str | None = None  # why the port was lost, once it was
        self._usual_wait = 0.0  # running mean of the waits that ended with bytes (s)
        self.reply_lag_s = 0.0  # running mean of how much later than its wire time a reply came

    # -- lost port ------------------------------------------------------------------------------
    def check(self, what: str) -> None:
        if self.lost is not None:
            raise PortLostError(
                f"{what}: serial port '{self.port}' failed earlier ({self.lost}); "
                "disconnect and connect again"
            )

    @contextmanager
    def guard(self, what: str) -> Iterator[None]:
        """Map any failure of the port inside to PortLostError, and remember it."""
        self.check(what)
        try:
            yield
        except BusError:  # a ConnectionError, hence an OSError: the bus's own verdicts pass
            raise
        except PORT_ERRORS as err:
            self.lost = f"{type(err).__name__}: {err}"
            raise PortLostError(f"{what}: serial port '{self.port}' failed: {err}") from err

    # -- timing ---------------------------------------------------------------------------------
    def wire_ms(self, n_bytes: int) -> float:
        return wire_ms(n_bytes, self.handler.baudrate)

    # -- output ---------------------------------------------------------------------------------
    def write(self, packet: list[int]) -> int:
        """Write a packet straight to the descriptor (pyserial's write adds its own select)."""
        data = bytes(packet)
        fd = self._fd()
        sent = 0
        while sent < len(data):
            try:
                sent += os.write(fd, data[sent:])
            except BlockingIOError:  # the OS buffer is full: wait until it takes bytes again
                _, ready, _ = select.select([], [fd], [], WRITE_TIMEOUT_S)
                if not ready:
                    raise OSError(f"the port took no bytes for {WRITE_TIMEOUT_S:g} s") from None
        return sent

    # -- input ----------------------------------------------------------------------------------
    def _fd(self) -> int:
        return self.handler.ser.fd

    def flush(self) -> None:
        """Forget everything received so far."""
        self.buf.clear()
        self.handler.ser.reset_input_buffer()

    def has_input(self) -> bool:
        """Whether bytes were received and not taken (what the OS holds is read in: one
        non-blocking read costs less than asking the OS how much it holds)."""
        return bool(self.buf) or self._read_available() > 0

    def _read_available(self, ready: bool = False) -> int:
        """Take what the OS holds (0: nothing yet; a raw tty read does not block).

        ``ready``: ``select`` said the port is readable, so no data means the device is gone.
        """
        try:
            data = os.read(self._fd(), 4096)
        except BlockingIOError:
            data = b""
        if not data and ready:
            raise OSError(5, "the port reports data but returns none (device gone)")
        self.buf += data
        return len(data)

    def wait(self, deadline: float) -> bool:
        """Read what arrives until ``deadline``; False when nothing came by then.

        Bytes that come within ``2 x`` the usual wait (at most ``SPIN_MAX_S``) are polled for,
        because waking from ``select`` costs tens of microseconds per reply (16 replies, or 16
        round trips on SCS, per observation); longer waits block. The usual wait adapts: on a
        loaded host replies take longer and the polling stops (polling 0.2 ms regardless cost
        25-45 % of the loop's rate there, measured).
        """
        if self._read_available():
            return True
        start = time.monotonic()
        if self._usual_wait < SPIN_MAX_S:
            spin_end = min(deadline, start + 2 * self._usual_wait)
            while time.monotonic() < spin_end:
                if self._read_available():
                    self._note_wait(start)
                    return True
        timeout = max(0.0, deadline - time.monotonic())
        ready, _, _ = select.select([self._fd()], [], [], timeout)
        if not (ready and self._read_available(ready=True)):
            return False
        self._note_wait(start)
        return True

    def note_reply_lag(self, lag_s: float) -> None:
        """The first reply of a request came ``lag_s`` after its wire time (adapter and OS
        latency, a servo's return delay): a late reply is shifted by as much."""
        self.reply_lag_s += 0.1 * (max(0.0, lag_s) - self.reply_lag_s)

    def _note_wait(self, start: float) -> None:
        # A wait beyond twice the spin limit says only that this reply was slow (a late one:
        # 7 ms), not how slow replies are: taken whole, one late reply stopped the polling for
        # the next 20 replies (SCS at 5 % late replies: about 0.5 ms of a 10 ms loop).
        waited = min(time.monotonic() - start, 2 * SPIN_MAX_S)
        self._usual_wait += 0.1 * (waited - self._usual_wait)

    def next_frame(self, parse: Parser, deadline: float) -> Frame | str | None:
        """The next frame ``parse`` finds (or its CORRUPT marker); None at the deadline."""
        while True:
            frame = parse(self.buf) if self.buf else None
            if frame is not None:
                return frame
            if not self.wait(deadline):
                return None

    def drain(self, quiet_s: float, max_s: float) -> int:
        """Discard input until the line has been quiet for ``quiet_s`` (at most ``max_s``)."""
        dropped = len(self.buf)
        self.buf.clear()
        end = time.monotonic() + max_s
        while True:
            now = time.monotonic()
            if now >= end:
                break
            ready, _, _ = select.select([self._fd()], [], [], min(quiet_s, end - now))
            if not ready:
                break  # quiet for quiet_s
            dropped += self._read_available(ready=True)
            self.buf.clear()
        self.handler.ser.reset_input_buffer()
        return dropped
