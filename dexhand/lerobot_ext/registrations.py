"""Import every module that registers a LeRobot config subclass (robot, teleop, env, policy)."""

import importlib

# Modules whose import runs a ``@XConfig.register_subclass`` decorator. A failing import
# raises: a half-registered plugin would make lerobot's CLIs reject our types confusingly.
REGISTERING_MODULES = (
    "dexhand.robots.real.dexhand_robot",
    "dexhand.robots.sim.sim_robot",
    "dexhand.teleop.config_gesture_teleop",
    "dexhand.people.config_expert_teleop",
    "dexhand.envs",
    "dexhand.policies.configuration_dexbc",
    "dexhand.people",  # not a config: the synthetic and operator hand-pose sources
)


def register_all() -> None:
    for name in REGISTERING_MODULES:
        importlib.import_module(name)
    from dexhand.lerobot_compat import install_durable_recording, install_teleop_recording

    install_durable_recording()  # every saved episode stays loadable (lerobot-record included)
    install_teleop_recording()  # a teleoperator's per-frame features (human keypoints) recorded
    from dexhand.lerobot_ext import fast_columns

    fast_columns.install()  # action chunks of image datasets read without decoding the images
    from dexhand.lerobot_ext import frame_cache

    frame_cache.install()  # camera frames decoded once (dexhand train, DEXHAND_FRAME_CACHE=1)
