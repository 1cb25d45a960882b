"""The hand: its model, the paper's analysis, the servo bus, the real robot and the MuJoCo twin.

``model/`` (hand description, kinematics, URDF/MJCF), ``analysis/`` (workspace, SLI, voids),
``bus/`` (wire protocol, checked bus, emulator), ``real/`` (the ``dexhand`` robot and its
calibration), ``sim/`` (the ``dexhand_sim`` robot and its scene); ``safety.py`` is the one
safety contract of every path to the actuators.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_export(package: str, name: str, module: str) -> Callable[[str], Any]:
    """A module ``__getattr__`` that gives ``name`` from ``module``, imported on first use.

    LeRobot finds a plugin's device class by stripping ``Config`` from the config's class
    name and looking it up in the config module's parent package
    (``lerobot.utils.import_utils.make_device_from_device_class``): ``real/`` and ``sim/``
    export their robot class this way, so that importing the package alone stays light.
    """

    def __getattr__(attr: str) -> Any:
        if attr == name:
            return getattr(importlib.import_module(module), name)
        raise AttributeError(f"module {package!r} has no attribute {attr!r}")

    return __getattr__
