"""Where ``lerobot-record`` starts an episode and each loop, for the robots it drives.

``dexhand_sim`` draws its per-episode scene there; the real hand learns there which episode a lost
port cuts, to have it re-recorded (:mod:`dexhand.robots.real.reconnect`).

lerobot-record 0.6.1 tells a robot nothing between episodes: it connects once, then per
episode calls ``record_loop(robot=..., dataset=..., ...)`` for ``episode_time_s`` (wall
clock, so the frame count is not exact), then, except after the last, ``record_loop`` again
without a dataset for ``reset_time_s`` (the reset phase), then ``dataset.save_episode()``; a
re-recorded episode runs ``record_loop`` with the dataset again. There is no ``robot.reset``.
The one reliable mark of an episode start is therefore a ``record_loop`` call that carries a
dataset: :func:`install` wraps the module's ``record_loop`` (``record`` looks it up as a
global at each call) so that such a call first runs ``robot.start_episode()``. Counting ticks
or watching the clock would drift with the wall-clock loop; the reset phase keeps the old
scene (the hand may be driven back), and a re-record draws a new object. A robot with
``bind_record_loop(events, recording)`` is given each loop's ``events`` (lerobot's own
``exit_early`` / ``rerecord_episode`` flags) and whether it records frames.
"""

from __future__ import annotations

import functools
import sys
from typing import Any

RECORD_MODULE = "lerobot.scripts.lerobot_record"


def install() -> bool:
    """Wrap lerobot-record's ``record_loop`` if that module is running (idempotent); True if
    the hook is in place."""
    module = sys.modules.get(RECORD_MODULE)
    if module is None or not hasattr(module, "record_loop"):
        return False
    original = module.record_loop
    if getattr(original, "_dexhand_episode_hook", False):
        return True

    @functools.wraps(original)
    def record_loop(*args: Any, **kwargs: Any):
        robot = kwargs.get("robot", args[0] if args else None)
        start = getattr(robot, "start_episode", None)
        if kwargs.get("dataset") is not None and callable(start):
            start()
        bind = getattr(robot, "bind_record_loop", None)
        if callable(bind):
            bind(kwargs.get("events"), kwargs.get("dataset") is not None)
        return original(*args, **kwargs)

    record_loop._dexhand_episode_hook = True
    module.record_loop = record_loop
    return True
