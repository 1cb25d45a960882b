"""The real hand as the ``dexhand`` LeRobot robot, and the calibration of its servos."""

from dexhand.robots import lazy_export

__getattr__ = lazy_export(__name__, "DexHand", "dexhand.robots.real.dexhand_robot")
