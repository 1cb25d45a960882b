"""A rendered scene camera of ``dexhand_sim``, shaped like a LeRobot camera."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


class SimCamera:
    """A rendered scene camera, shaped like a LeRobot camera (``read``, width, height, fps).

    It renders the simulation's current state, so it is connected exactly when the robot is.
    """

    def __init__(
        self,
        sim_getter: Callable[[], Any],  # the robot's HandSim, None when disconnected
        name: str,
        width: int,
        height: int,
        fps: float,
    ):
        self._sim = sim_getter
        self.name, self.width, self.height, self.fps = name, width, height, fps

    @property
    def is_connected(self) -> bool:
        return self._sim() is not None

    def read(self) -> np.ndarray:
        """An RGB frame (height, width, 3) uint8 of the scene as it is now."""
        sim = self._sim()
        if sim is None:
            raise RuntimeError(f"camera {self.name!r}: the simulated hand is not connected")
        return sim.render(self.width, self.height, self.name)

    def async_read(self, timeout_ms: float = 0.0) -> np.ndarray:
        """Same as :meth:`read`: rendering is synchronous and never stale."""
        return self.read()
