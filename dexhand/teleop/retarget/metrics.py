"""How well a retargeted sequence follows the human: fingertip errors and thumb gaps (mm).

Used by benchmarks/bench_retarget.py and the tests; the retargeter itself does not need them.
"""

from __future__ import annotations

import numpy as np

from dexhand.robots.model.kinematics import HandKinematics
from dexhand.teleop.keypoints import TIPS, WRIST
from dexhand.teleop.pinch import PINCH_FINGERS
from dexhand.teleop.retarget.retargeter import Retargeter
from dexhand.teleop.retarget.terms import MM, TIP_FRAME


def fingertip_errors_mm(
    kp_palm: np.ndarray, q: np.ndarray, retargeter: Retargeter, alpha: float
) -> np.ndarray:
    """|| alpha v_H - v_R || of the fingertip-to-palm TSVs, mm; (..., 4) in servo-ID order.

    ``kp_palm`` (..., 21, 3) m in the palm frame, ``q`` (..., 16) radians.
    """
    pts = retargeter.robot_points(q)
    kp_palm = np.asarray(kp_palm, float)
    errs = []
    for name in retargeter.names:
        human = alpha * MM * (kp_palm[..., TIPS[name], :] - kp_palm[..., WRIST, :])
        errs.append(np.linalg.norm(human - pts[name][..., TIP_FRAME, :], axis=-1))
    return np.stack(errs, axis=-1)


def thumb_gaps_mm(q: np.ndarray, retargeter: Retargeter) -> dict[str, np.ndarray]:
    """Robot thumb-tip-to-fingertip distances (mm) for index, middle, ring; q (..., 16) rad."""
    gaps = HandKinematics(retargeter.hand).thumb_gaps(q)
    return {f: 1000.0 * gaps[f] for f in PINCH_FINGERS}
