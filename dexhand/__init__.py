"""DexHand: the software stack of a 16-DoF serial-bus-servo dexterous hand.

Import path = file path: ``dexhand.robots`` (the hand model, analysis, bus, emulator, sim),
``dexhand.teleop`` (hand-pose sources, filters, retargeting, the teleoperator),
``dexhand.policies`` (the BC policy plugin), ``dexhand.configs`` (YAML data) and
``dexhand.lerobot_ext`` (LeRobot glue: registrations, env, the ``dexhand`` CLI).
"""

__version__ = "0.1.0"
