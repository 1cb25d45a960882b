"""The hand: its model, the paper's analysis, the servo bus, the real robot and the MuJoCo twin.

``model/`` (hand description, kinematics, URDF/MJCF), ``analysis/`` (workspace, SLI, voids),
``bus/`` (wire protocol, checked bus, emulator), ``real/`` (the ``dexhand`` robot and its
calibration), ``sim/`` (the ``dexhand_sim`` robot and its scene); ``safety.py`` is the one
safety contract of every path to the actuators.
"""
