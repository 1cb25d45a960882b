"""Import every module that registers a LeRobot config subclass (robot, teleop, env, policy)."""

import importlib

# Modules whose import runs a ``@XConfig.register_subclass`` decorator. A module that does
# not exist yet is skipped, so the plugin works while the stack is being built up.
_REGISTERING_MODULES = (
    "dexhand.robots.dexhand_robot",
    "dexhand.robots.sim_robot",
    "dexhand.teleop.config_gesture_teleop",
    "dexhand.lerobot_ext.env",
    "dexhand.policies.configuration_dexbc",
)


def register_all() -> None:
    for name in _REGISTERING_MODULES:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name != name:
                raise
