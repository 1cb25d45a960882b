"""The hand: model, kinematics, analysis, the servo-bus robot, the emulator, the MuJoCo twin.

LeRobot finds a plugin's device class by stripping ``Config`` from the config's class name and
looking it up in the config module's parent package (``lerobot.utils.import_utils.
make_device_from_device_class``). The robot classes are therefore exported here, lazily, so
that importing ``dexhand.robots`` pulls in neither MuJoCo nor the servo SDKs.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY_EXPORTS = {
    "DexHand": "dexhand.robots.dexhand_robot",
    "DexHandSim": "dexhand.robots.sim_robot",
}


def __getattr__(name: str) -> Any:
    module = _LAZY_EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
