"""LeRobot plugin entry point: importing this module registers DexHand's device types."""

from dexhand.lerobot_ext.registrations import register_all

register_all()
