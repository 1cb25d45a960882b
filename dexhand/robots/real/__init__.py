"""The real hand as the ``dexhand`` LeRobot robot, and the calibration of its servos.

LeRobot finds a plugin's device class by stripping ``Config`` from the config's class name
and looking it up in the config module's parent package (``lerobot.utils.import_utils.
make_device_from_device_class``): this package exports it, lazily, so that importing the
package alone pulls in no heavy dependency.
"""

from __future__ import annotations

import importlib
from typing import Any


def __getattr__(name: str) -> Any:
    if name == "DexHand":
        return getattr(importlib.import_module("dexhand.robots.real.dexhand_robot"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
