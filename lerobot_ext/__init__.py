"""DexHand: the software stack of a 16-DoF serial-bus-servo dexterous hand.

The import namespace maps the repository's folders: ``dexhand`` is ``lerobot_ext/`` (LeRobot
glue and the CLI), ``dexhand.robots`` is ``robots/``, ``dexhand.teleop`` is ``teleop/``,
``dexhand.policies`` is ``policies/`` and ``dexhand.configs`` is ``configs/``.
"""

__version__ = "0.1.0"
