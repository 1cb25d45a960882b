"""The clamp tests' shared reference: the paper's joint limits and the documented step limit.

Written here from the paper's Table III (degrees, servo-ID order) and the documented default
``max_relative_target`` of ``dexhand_sim`` and the ``dexhand`` env (20 degrees per step, from
the present position), never imported from the code under test: loosening a limit in the code
must not loosen its test. Used by test_env.py, test_sim_robot.py and test_robot_safety.py.
"""

from __future__ import annotations

import numpy as np

FINGER_LIMITS = [(-10, 100), (-90, 90), (-10, 100), (-10, 100)]
THUMB_LIMITS = [(0, 90), (-10, 100), (-10, 100), (-10, 100)]
LOWER = np.array([lo for lo, _ in FINGER_LIMITS * 3 + THUMB_LIMITS], dtype=float)
UPPER = np.array([hi for _, hi in FINGER_LIMITS * 3 + THUMB_LIMITS], dtype=float)
MID = (LOWER + UPPER) / 2
STEP_DEG = 20.0  # dexhand_sim's and the env's default step limit (the bus robot's is 10)
EXACT = 1e-6  # the clamps are arithmetic: no slack

# (start, action, expected joint targets) in degrees, for the 20-degree step from the present
# position: the pytest.parametrize table of the sim robot's and the env's clamp tests.
CLAMP_CASES = [
    (UPPER - 5, UPPER + 30, UPPER),  # the step would allow upper + 15: the limit wins
    (LOWER + 5, LOWER - 30, LOWER),
    (MID, MID + 100, MID + STEP_DEG),  # 20 degrees per step from the present position
    (MID, MID - 100, MID - STEP_DEG),
    (MID, MID + 7, MID + 7),  # within both: sent as given
    (MID, MID - 19.5, MID - 19.5),
]
