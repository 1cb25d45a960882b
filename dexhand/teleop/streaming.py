"""Streaming plumbing shared by frame readers and hand-pose sources: a producer thread, pacing."""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable
from typing import Any


class Producer:
    """Calls ``produce`` in a daemon thread and hands its items over through a bounded queue.

    The thread ends after handing over a None (the end of the stream) or an exception of
    ``produce`` (re-raised by :meth:`get`, not lost in the thread), or when stopped. A full
    queue blocks the thread (every item in order) unless ``drop_old``, which keeps only the
    newest item so that a slow consumer sees fresh items rather than a growing backlog.
    """

    def __init__(
        self,
        produce: Callable[[], Any],
        depth: int,
        drop_old: bool = False,
        name: str | None = None,
    ) -> None:
        self.produce = produce
        self.drop_old = drop_old
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def _put(self, item: Any) -> bool:
        while not self._stop.is_set():
            if self.drop_old:
                with contextlib.suppress(queue.Empty):
                    self._queue.get_nowait()  # keep only the newest
            try:
                self._queue.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _loop(self) -> None:
        try:
            while not self._stop.is_set():
                item = self.produce()
                if not self._put(item) or item is None:
                    return
        except BaseException as err:  # handed to the consumer
            self._put(err)

    def get(self) -> Any:
        """The next item (blocking); None at the end of the stream; ``produce``'s error raised."""
        item = self._queue.get()
        if isinstance(item, BaseException):
            raise item
        return item

    def stop(self, timeout: float) -> None:
        """Stop the thread, waiting up to ``timeout`` seconds for it to finish."""
        self._stop.set()
        self._thread.join(timeout=timeout)


def pace(t0: float, n: int, fps: float) -> None:
    """Sleep until item ``n`` is due at ``fps`` from ``t0`` (``time.monotonic``), as live."""
    wait = t0 + n / fps - time.monotonic()
    if wait > 0:
        time.sleep(wait)
