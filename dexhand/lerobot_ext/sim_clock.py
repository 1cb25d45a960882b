"""Simulated time for ``lerobot-record`` on ``dexhand_sim``: one control period per frame.

Why: on the wall clock a recording loses frames whenever a step takes longer than 1/fps (the
scripted expert plans for about a second at an episode's first frame; a busy machine is slower
everywhere), so a T-second episode holds a varying number of frames and a recording depends on
the machine's load. The simulator has no wall clock to keep up with: inside :func:`sim_time`
lerobot-record's loop reads a clock that advances exactly 1/fps per control period, so every
episode holds ceil(T * fps) frames and the recording runs as fast as the CPU allows. Only
``lerobot_record``'s own ``time`` and ``precise_sleep`` are replaced (names checked by
``tests/test_lerobot_compat.py``); the loop, robot, teleoperator and dataset writer run
unchanged. Not
for the real hand: its servos and a person at a camera run on the wall clock.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

# The names of lerobot.scripts.lerobot_record that sim_time replaces.
PATCHED = ("lerobot.scripts.lerobot_record:time", "lerobot.scripts.lerobot_record:precise_sleep")


class SimClock:
    """A ``time`` module whose ``perf_counter`` counts control periods: ``frames / fps``."""

    def __init__(self, fps: int) -> None:
        if fps < 1:
            raise ValueError(f"fps must be >= 1, got {fps}")
        self.fps = fps
        self.frames = 0

    def perf_counter(self) -> float:
        return self.frames / self.fps

    def precise_sleep(self, seconds: float) -> None:
        """The loop's wait for its next period: the period ends at once (never late)."""
        self.frames += 1

    def __getattr__(self, name: str) -> Any:  # anything else: the real time module
        return getattr(time, name)


@contextmanager
def sim_time(fps: int, clock: SimClock | None = None) -> Iterator[SimClock]:
    """Inside, lerobot-record (in this process) runs on ``clock`` (a new :class:`SimClock`)."""
    import lerobot.scripts.lerobot_record as script

    clock = clock or SimClock(fps)
    saved = script.time, script.precise_sleep
    script.time, script.precise_sleep = clock, clock.precise_sleep
    try:
        yield clock
    finally:
        script.time, script.precise_sleep = saved
