"""User errors (the ``dexhand`` CLI prints them as one line, exit code 2); option checks."""

from __future__ import annotations


class DexHandUserError(Exception):
    """Bad input or set-up the user can fix; the message says what is wrong and what to do.

    Subclass it (together with ``ValueError`` where callers already catch that) for errors that
    are never a bug of the project: the CLI then prints the message alone, without a traceback
    (``dexhand --debug`` shows it).
    """


class OptionError(DexHandUserError, ValueError):
    """A command-line option (or the keyword argument behind it) out of its range."""


def require_at_least(option: str, value: float | None, minimum: float, why: str = "") -> None:
    """Raise :class:`OptionError` naming ``option`` when ``value`` is below ``minimum``.

    ``None`` (not given: the preset's value is used) passes; checked before any work starts,
    so a bad count fails in one line instead of deep inside lerobot (``--steps 0`` used to be a
    ``ZeroDivisionError`` in the learning-rate schedule).
    """
    if value is not None and not value >= minimum:  # `not >=`: NaN fails too
        raise OptionError(f"{option} must be at least {minimum:g}, got {value:g}{why}")


def require_positive(option: str, value: float | None, why: str = "") -> None:
    """Raise :class:`OptionError` naming ``option`` unless ``value`` is None or above 0."""
    if value is not None and not value > 0:
        raise OptionError(f"{option} must be greater than 0, got {value:g}{why}")
