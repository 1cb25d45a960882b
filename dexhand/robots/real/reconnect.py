"""A lost port does not end the session: the robot waits for the adapter and goes on.

A USB adapter that resets (a cable knocked, a hub that browns out) makes every bus call raise
:class:`PortLostError`. With ``robot.reconnect_s > 0`` the robot then writes nothing (the servos
keep power and hold the last goal), closes the dead descriptor and tries to open the port again
with back-off for ``reconnect_s``: the same path first, else the same adapter found by its USB
serial number (it may come back as another ``/dev/ttyUSB*``). Once open it re-checks the servos
(ping and model number in the bus handshake, then the calibration they hold), writes the last
goal again and makes the call that failed once more. A port still gone after ``reconnect_s``
raises :class:`PortGoneError` (a ``PortLostError``) naming the port and the time waited.

A bus that goes silent is handled the same way: a read that failed all its attempts
(:class:`NoReplyError`, :class:`BadReplyError`: a servo browned out, a burst of noise, a host
too loaded to read the line in time) is not worth ending a day's session for. The port is
reopened and the servos pinged and re-checked as after a loss; a servo still mute after
``reconnect_s`` raises the read's own error type, naming the servo.

The episode in progress (lerobot-record): discarded as a whole and recorded again, through
lerobot's own re-record path (``rerecord_episode``), never kept with a gap: frames stop while
the port is away, and an episode whose hand jumps over seconds would teach a policy the jump.
Saved episodes are untouched. A loss during the reset phase discards nothing.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from serial.tools import list_ports

from dexhand.robots.bus.errors import (
    BadReplyError,
    BusError,
    NoReplyError,
    PortLostError,
    ServoStatusError,
)
from dexhand.robots.bus.transport import PORT_ERRORS

logger = logging.getLogger(__name__)
T = TypeVar("T")
MAX_WAIT_S = 1.0  # the back-off stops growing here: a port back is found within a second
MAX_RECOVERIES = 3  # per call: a port lost again at once is retried, a flapping one ends it


class PortGoneError(PortLostError):
    """The port did not come back within ``reconnect_s``: the session ends here."""


@dataclass
class PortLoss:
    """One loss: when, how long until the servos answered again, and on which path."""

    at: float  # time.monotonic() of the loss
    outage_s: float
    path: str
    discarded_episode: bool


def adapter_serial(port: str) -> str | None:
    """The USB serial number of the adapter behind ``port`` (None: not a USB adapter)."""
    real = os.path.realpath(port)
    for info in list_ports.comports():
        if os.path.realpath(info.device) == real:
            return info.serial_number or None
    return None


def find_port(path: str, serial_number: str | None) -> str | None:
    """Where the adapter is now: ``path`` if it exists, else the device with its serial."""
    if os.path.exists(path):
        return path
    if serial_number:
        for info in list_ports.comports():
            if info.serial_number == serial_number:
                return info.device
    return None


class PortKeeper:
    """The robot's bus calls, kept alive over lost ports (see the module docstring)."""

    def __init__(self, bus: Any, reconnect_s: float, backoff_s: float, recheck: Callable[[], None]):
        self.bus = bus
        self.reconnect_s = reconnect_s
        self.backoff_s = backoff_s
        self.recheck = recheck  # after the handshake: calibration, last goal, torque
        self.path = bus.port
        self.serial_number: str | None = None
        self.losses: list[PortLoss] = []
        self._events: dict | None = None  # lerobot-record's events, while a loop runs
        self._recording = False

    def connected(self) -> None:
        """Note the adapter of the port just opened (its serial number finds it again)."""
        self.path = self.bus.port
        self.serial_number = adapter_serial(self.path)

    def bind_record_loop(self, events: dict | None, recording: bool) -> None:
        """lerobot-record starts a loop: ``recording`` when it adds frames to an episode."""
        self._events, self._recording = events, recording

    def call(self, fn: Callable[[], T]) -> T:
        """``fn()``; after a lost port, the reconnection, then ``fn()`` again."""
        for _ in range(MAX_RECOVERIES):
            try:
                return fn()
            except (PortLostError, NoReplyError, BadReplyError) as err:
                if self.reconnect_s <= 0 or isinstance(err, PortGoneError):
                    raise
                self.recover(err)
        return fn()

    def recover(self, err: BusError) -> None:
        """Reopen the port within ``reconnect_s``, else raise :class:`PortGoneError` (a lost
        port) or the read's own error (a bus that stayed silent)."""
        start = time.monotonic()
        what = "lost" if isinstance(err, PortLostError) else "silent"
        self._say(f"port '{self.path}' {what} ({err}); holding the last goal, retrying for "
                  f"{self.reconnect_s:g} s")  # fmt: skip
        last: BaseException = err
        wait = self.backoff_s
        while True:
            self._close()
            path = find_port(self.path, self.serial_number)
            if path is None:
                last = FileNotFoundError(f"no device at '{self.path}' nor with its serial number")
            else:
                try:
                    self._reopen(path)
                    break
                except (ConnectionError, ServoStatusError, *PORT_ERRORS) as why:
                    last = why
            left = start + self.reconnect_s - time.monotonic()
            if left <= 0:
                self._close()
                if not isinstance(err, PortLostError):
                    raise type(err)(
                        f"servos on '{self.path}' still not answering after "
                        f"{self.reconnect_s:g} s (last try: {last}); saved episodes are kept"
                    ) from err
                raise PortGoneError(
                    f"serial port '{self.path}' did not come back within {self.reconnect_s:g} s "
                    f"(last try: {last}); saved episodes are kept"
                ) from err
            time.sleep(min(wait, left))
            wait = min(2 * wait, MAX_WAIT_S)
        self._after(start, path)

    def _reopen(self, path: str) -> None:
        bus = self.bus
        bus.port = bus.line.port = path
        bus.port_handler.setPortName(path)
        bus.connect(handshake=True)  # ping and model number of every servo
        self.recheck()

    def _close(self) -> None:
        handler = self.bus.port_handler
        try:
            if handler.ser is not None:
                handler.ser.close()
        except PORT_ERRORS:
            pass
        handler.is_open = False

    def _after(self, start: float, path: str) -> None:
        discard = bool(self._recording and self._events is not None)
        if discard:
            self._events["rerecord_episode"] = True
            self._events["exit_early"] = True
        outage = time.monotonic() - start
        self.losses.append(PortLoss(start, outage, path, discard))
        then = "the episode in progress is discarded and recorded again" if discard else "going on"
        self._say(f"port back on '{path}' after {outage:.1f} s, servos checked; {then}")

    @staticmethod
    def _say(message: str) -> None:
        """The operator sees it: the log and the terminal (lerobot's log may be quiet)."""
        logger.warning(message)
        print(f"dexhand: {message}", file=sys.stderr, flush=True)


def recheck_servos(robot: Any) -> None:
    """The servos after a reconnection: they hold the robot's calibration (else another hand or
    reset servos: a :class:`CalibrationError` ends the session); the last goal is written
    again, except to a servo found with torque off: it restarted (lost power) and holds its
    present pose, not a jump back to the last goal.
    """
    from dexhand.robots.real.calibration import CalibrationError

    if not robot.is_calibrated:
        raise CalibrationError(
            f"after reconnecting, the servos on '{robot.bus.port}' do not hold the calibration "
            f"of {robot} (another hand, or servos reset): recalibrate before going on"
        )
    regs = robot.bus.read_registers(["Present_Position", "Torque_Enable"])
    relaxed_off = robot.relaxer.torque_off_ids()
    restarted = [
        k
        for k, j in enumerate(robot.joints)
        if not regs["Torque_Enable"][j.id] and j.id not in relaxed_off
    ]
    goals = {j.id: j.to_ticks(float(robot._goal_deg[k])) for k, j in enumerate(robot.joints)}
    for k in restarted:  # its present pose, not a jump back to the last goal
        j = robot.joints[k]
        goals[j.id] = regs["Present_Position"][j.id]
        robot._goal_deg[k] = j.to_deg(goals[j.id])
    robot.bus.write_goal_ticks(goals)  # again: a servo that went deaf may have missed the last
    for k in restarted:
        robot.bus.enable_torque(robot.joints[k].name)
    if restarted:
        names = ", ".join(robot.joints[k].name for k in restarted)
        PortKeeper._say(f"servos {names} restarted (lost power?): they hold their present pose")
    robot.relaxer.reapply()
