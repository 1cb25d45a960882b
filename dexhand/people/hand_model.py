"""The human hand as a kinematic model: segment lengths, joint angles, and the 21 keypoints.

- :class:`HandShape`: the segment geometry of one hand, sampled with human size variation.
- :class:`HandAngles`: the joint angles of one pose (radians).
- :func:`finger_points`, :func:`thumb_points`, :func:`hand_points`: forward kinematics to
  MediaPipe-ordered keypoints in the palm frame (right hand).

The synthetic hand (:mod:`dexhand.people.synthetic_hand`), its handshapes and the scene
operator's hand all pose this model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexhand.teleop.keypoints import DIGIT_KEYPOINTS, FINGERS

# Mean adult hand (metres, right hand, palm frame). Wrist-to-middle-tip about 18.5 cm.
_MCP = {"index": (0.004, 0.022, 0.090), "middle": (0.004, 0.0, 0.094),
        "ring": (0.002, -0.019, 0.088), "pinky": (0.0, -0.036, 0.078)}  # fmt: skip
_PHALANX = {"index": (0.040, 0.024, 0.020), "middle": (0.044, 0.028, 0.021),
            "ring": (0.041, 0.027, 0.021), "pinky": (0.033, 0.019, 0.019)}  # fmt: skip
_SPLAY = {"index": 0.10, "middle": 0.0, "ring": -0.10, "pinky": -0.20}  # rad, about +x
_THUMB_CMC = (0.012, 0.022, 0.024)
_THUMB_LEN = (0.042, 0.032, 0.026)  # metacarpal, proximal, distal
# Thumb joints (cmc_abd, cmc_flex, mcp, ip), radians: bounds and the relaxed pose.
_THUMB_LO = np.radians([-45.0, -25.0, -15.0, -15.0])
_THUMB_HI = np.radians([85.0, 95.0, 80.0, 90.0])
_THUMB_NATURAL = np.radians([20.0, 30.0, 20.0, 15.0])

# A person's active range of motion (degrees; flexion positive, hyperextension negative): the
# bounds a posed hand must keep to be a plausible person. Fingers (mcp_flex, mcp_abd, pip,
# dip): MCP 45 hyperextension to 90 flexion, PIP 0-100, DIP 0-80, after the reference values of
# the Electronic Textbook of Hand Surgery (Eaton, "Normal Range of Motion Reference Values",
# e-hand.com); MCP abduction 20 either way, the usual goniometric norm (that table gives none).
# Thumb (cmc_abd, cmc_flex, mcp, ip): MCP 10 hyperextension to 55, IP 15 hyperextension to 80
# (the same table). The model's two CMC angles are not the table's palmar and radial
# abduction (the thumb's opposition combines them), so they keep the model's bounds.
FINGER_ROM_DEG = ((-45.0, 90.0), (-20.0, 20.0), (0.0, 100.0), (0.0, 80.0))
THUMB_ROM_DEG = ((-45.0, 85.0), (-25.0, 95.0), (-10.0, 55.0), (-15.0, 80.0))
FINGER_ROM = np.radians(FINGER_ROM_DEG).T  # (2, 4): lower, upper
THUMB_ROM = np.radians(THUMB_ROM_DEG).T


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _thumb_base() -> np.ndarray:
    """Rest frame of the thumb metacarpal: z along it, x toward the thumb's palmar side."""
    z = np.array([0.15, 0.70, 0.60])
    z /= np.linalg.norm(z)
    x = np.array([0.6, -0.8, 0.0])
    x -= x.dot(z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


_THUMB_R0 = _thumb_base()


@dataclass(frozen=True)
class HandShape:
    """Segment geometry of one human hand (metres)."""

    mcp: dict[str, np.ndarray]
    phalanx: dict[str, np.ndarray]
    thumb_cmc: np.ndarray
    thumb_len: np.ndarray
    scale: float

    @classmethod
    def sample(cls, rng: np.random.Generator, scale: float | None = None) -> HandShape:
        """Overall scale ~ N(1, 0.07) clipped to [0.85, 1.15], each segment +-4 % on top."""
        if scale is None:
            scale = float(np.clip(rng.normal(1.0, 0.07), 0.85, 1.15))

        def jitter(v: tuple[float, ...]) -> np.ndarray:
            return scale * np.asarray(v) * rng.uniform(0.96, 1.04, size=len(v))

        return cls(
            mcp={f: jitter(_MCP[f]) for f in FINGERS},
            phalanx={f: jitter(_PHALANX[f]) for f in FINGERS},
            thumb_cmc=jitter(_THUMB_CMC),
            thumb_len=jitter(_THUMB_LEN),
            scale=scale,
        )

    @property
    def length(self) -> float:
        """Wrist to middle fingertip with the hand flat (m)."""
        return float(np.linalg.norm(self.mcp["middle"]) + self.phalanx["middle"].sum())


@dataclass
class HandAngles:
    """Joint angles of one pose (radians). Fingers: (mcp_flex, mcp_abd, pip, dip)."""

    fingers: dict[str, np.ndarray]
    thumb: np.ndarray  # (cmc_abd, cmc_flex, mcp, ip)

    def lerp(self, other: HandAngles, s: float) -> HandAngles:
        return HandAngles(
            {f: (1 - s) * self.fingers[f] + s * other.fingers[f] for f in self.fingers},
            (1 - s) * self.thumb + s * other.thumb,
        )


def outside_rom(angles: HandAngles, tol_deg: float = 0.01) -> list[str]:
    """The joints of ``angles`` outside a person's range (``<digit>.<joint>``); [] if none."""
    names = {"finger": ("mcp_flex", "mcp_abd", "pip", "dip"),
             "thumb": ("cmc_abd", "cmc_flex", "mcp", "ip")}  # fmt: skip
    tol = np.radians(tol_deg)
    out = []
    for digit, a in (*angles.fingers.items(), ("thumb", angles.thumb)):
        lo, hi = THUMB_ROM if digit == "thumb" else FINGER_ROM
        joints = names["thumb" if digit == "thumb" else "finger"]
        out += [f"{digit}.{j}" for j, v, a_, b in zip(joints, a, lo, hi, strict=True)
                if not a_ - tol <= v <= b + tol]  # fmt: skip
    return out


def finger_points(shape: HandShape, finger: str, a: np.ndarray) -> np.ndarray:
    """(4, 3) mcp, pip, dip, tip of one finger for angles (mcp_flex, mcp_abd, pip, dip)."""
    rot = _rx(-(_SPLAY[finger] + a[1])) @ _ry(a[0])  # positive splay/abd: toward the thumb
    pts = [shape.mcp[finger]]
    for length, bend in zip(shape.phalanx[finger], (0.0, a[2], a[3]), strict=True):
        rot = rot @ _ry(bend)
        pts.append(pts[-1] + rot[:, 2] * length)
    return np.array(pts)


def thumb_points(shape: HandShape, a: np.ndarray) -> np.ndarray:
    """(4, 3) cmc, mcp, ip, tip of the thumb for angles (cmc_abd, cmc_flex, mcp, ip)."""
    rot = _THUMB_R0 @ _rx(-a[0]) @ _ry(a[1])
    pts = [shape.thumb_cmc]
    for length, bend in zip(shape.thumb_len, (0.0, a[2], a[3]), strict=True):
        rot = rot @ _ry(bend)
        pts.append(pts[-1] + rot[:, 2] * length)
    return np.array(pts)


def hand_points(shape: HandShape, angles: HandAngles) -> np.ndarray:
    """(21, 3) keypoints in MediaPipe order, right hand, palm frame."""
    kp = np.zeros((21, 3))
    kp[list(DIGIT_KEYPOINTS["thumb"])] = thumb_points(shape, angles.thumb)
    for f in FINGERS:
        kp[list(DIGIT_KEYPOINTS[f])] = finger_points(shape, f, angles.fingers[f])
    return kp


def _curl(mcp: float, pip: float, dip: float, abd: float = 0.0) -> np.ndarray:
    return np.radians([mcp, abd, pip, dip])


# Base finger poses per gesture (degrees: mcp, pip, dip), before per-hand variation.
_OPEN = _curl(5, 5, 3)
_RELAXED = _curl(15, 15, 8)
_FIST = _curl(85, 100, 60)
_PINCH_CURL = {"index": _curl(40, 40, 25, 3), "middle": _curl(50, 45, 25, 4),
               "ring": _curl(55, 50, 28, 8)}  # fmt: skip
