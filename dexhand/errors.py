"""The project's user-error base: what the ``dexhand`` CLI reports as one line, exit code 2."""

from __future__ import annotations


class DexHandUserError(Exception):
    """Bad input or set-up the user can fix; the message says what is wrong and what to do.

    Subclass it (together with ``ValueError`` where callers already catch that) for errors that
    are never a bug of the project: the CLI then prints the message alone, without a traceback
    (``dexhand --debug`` shows it).
    """
