"""The checked bus's exceptions: no reply, bad reply, lost port, missing or faulted servo."""

from __future__ import annotations

from dexhand.errors import DexHandUserError


class BusError(ConnectionError):
    """A transaction that failed after all retries; the message names motor and register."""


class NoReplyError(BusError):
    """A motor never answered (dropped, late beyond the timeout, or absent)."""


class BadReplyError(BusError):
    """Replies kept arriving corrupted, truncated, from the wrong motor or out of step."""


class PortLostError(BusError):
    """The serial port itself failed (cable pulled, adapter reset)."""


class MissingMotorsError(BusError):
    """Some configured motors did not answer at connect."""

    def __init__(self, message: str, missing: list[int]):
        super().__init__(message)
        self.missing = missing


class ServoStatusError(DexHandUserError, RuntimeError):
    """A servo answered but flags a fault (overload, overheat, voltage, ...).

    A user error (the ``dexhand`` CLI reports it in one line): the fix is on the hand (unload,
    cool down, check the supply), not in the code; still a ``RuntimeError`` for its callers.
    """

    def __init__(self, message: str, motor_id: int, flags: list[str]):
        super().__init__(message)
        self.motor_id = motor_id
        self.flags = flags


class AttemptFailed(Exception):
    """One failed attempt of one motor (internal to the checked bus).

    ``kind`` is 'timeout', 'bad' or 'status' (a flagged reply, ``error`` its error byte).
    """

    def __init__(self, kind: str, reason: str, error: int = 0):
        super().__init__(reason)
        self.kind = kind
        self.reason = reason
        self.error = error
