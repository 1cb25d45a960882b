"""The emulator's port as a USB adapter gives it: a pty, a stable by-id link, a reset.

Why a link: a pty reopened while a client still holds the old one comes back under another
path (the kernel frees ``/dev/pts/N`` only when every descriptor on it is closed), as an
adapter that resets may come back as ``/dev/ttyUSB1`` instead of ``/dev/ttyUSB0``; udev's
``/dev/serial/by-id/...`` link names the adapter and follows it. The emulator's link plays
that part: it is removed while the port is gone and points at the new pty when it is back.
"""

from __future__ import annotations

import os
import tty
from pathlib import Path


def open_pty() -> tuple[int, int, str]:
    """A raw pseudo-terminal: (master fd, slave fd, slave path)."""
    master, slave = os.openpty()
    tty.setraw(master)  # no echo, no line discipline: bytes pass through untouched
    tty.setraw(slave)
    return master, slave, os.ttyname(slave)


def point_link(link: Path, target: str) -> None:
    """Make ``link`` name ``target`` in one rename (a client never sees a half-made link)."""
    link.parent.mkdir(parents=True, exist_ok=True)
    tmp = link.with_name(link.name + ".new")
    tmp.unlink(missing_ok=True)
    os.symlink(target, tmp)
    os.replace(tmp, link)


def remove_link(link: Path | None) -> None:
    """The device is gone: its by-id link goes with it."""
    if link is not None:
        link.unlink(missing_ok=True)
