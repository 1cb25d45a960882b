"""Deep curls follow the person's joint angles: the fingers' grasp-depth mapping.

Why: the retargeter matches ``alpha`` times the human fingertip-to-wrist vectors with the
robot's. That works for open hands and pinches, but not for a grasp. This robot's fingers
curl back over its palm: at the grasp_hold plans its fingertips come within 33-47 mm of the
wrist. A scaled human finger cannot: curled as far as a person's range of motion allows
(MCP 90, PIP 100, DIP 80 degrees), its scaled tip stays 93-126 mm from the wrist. So a person
who closes their hand around an object got a robot that stops short of it.

What it does: per finger (index, middle, ring), the human curl ``c`` (MCP flexion + PIP + DIP,
read from the keypoints) above ``curl_follow_deg[0]`` blends the finger's keypoint targets
toward the robot's own points at the person's joint angles (:func:`CurlMap.robot_angles`),
wholly from ``curl_follow_deg[1]`` on; a pinching finger takes its activation's share off the
blend (none is left from ``ANCHOR_FULL``: a pinch's targets are the pinch anchors'). Below the
ramp nothing changes. On the real ASL development photos the straight fingers curl 53-78 degrees
at their 95th percentiles (per handshape and finger), the pinching fingers 92-164 (5-95 %) and
the fingers curled under a resting thumb 125-228. The default ramp, 120-170 degrees, starts
above the straight fingers and above a loose "O" (fingers curved as around a ball, 125-135
degrees, the thumb 20-35 mm apart: no pinch, which an earlier ramp turned into robot pinches in
15-25 % of the synthetic hands' frames), and follows the person before a grasp closes (a
grasp_hold plan's pre-shape is 140-200 degrees of a person's curl). The scene operator's
grasp_hold held 41 / 42 / 43 of 50 episodes with ramps from 165 / 130 / 120 degrees, 45-46 from
90 (its failures mostly balls, pushed away on the approach).

The map of angles, person -> robot: each flexion joint scaled by the ratio of the robot's
range to a person's (:data:`~dexhand.people.hand_model.FINGER_ROM_DEG`: a fist is a fist);
the abduction is the finger's splay (the turn of its flexion plane about the palm normal)
less a person's splay at rest, times ``curl_abd_gain`` (2: a person's 20 degrees either way
reach the 30-40 degrees the grasp plans spread the robot's fingers by).
"""

from __future__ import annotations

import math

import numpy as np

from dexhand.robots.model.kinematics import LeanChain
from dexhand.teleop.keypoints import DIGIT_KEYPOINTS
from dexhand.teleop.retarget.terms import ANCHOR_FULL

CURL_FINGERS = ("index", "middle", "ring")
# A person's finger splay at rest (deg): the median on the ASL 4 development photos (four
# fingers held straight and together), index, middle, ring.
REST_SPLAY_DEG = {"index": 11.0, "middle": -6.0, "ring": -13.0}
# A person's flexion range (deg, MCP, PIP, DIP): hand_model.FINGER_ROM_DEG's upper bounds
# (Eaton's reference values); kept here so that the teleop side does not import the people.
HUMAN_FLEX_DEG = (90.0, 100.0, 80.0)
# Robot frames matching a finger's keypoints (mcp, pip, dip, tip): F0, F2, F3, F4.
ROBOT_FRAMES = (0, 2, 3, 4)


def _unit(v: tuple[float, float, float]) -> tuple[float, float, float]:
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) or 1e-12
    return v[0] / n, v[1] / n, v[2] / n


def _sub(a, b) -> tuple[float, float, float]:
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b) -> tuple[float, float, float]:
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


def _bends(pts) -> tuple[tuple, tuple, tuple, float, float, float]:
    """The unit bones of a finger's (mcp, pip, dip, tip) and its MCP flexion, PIP and DIP."""
    u1, u2, u3 = (_unit(_sub(pts[k + 1], pts[k])) for k in range(3))
    flex = math.asin(max(-1.0, min(1.0, u1[0])))
    pip = math.acos(max(-1.0, min(1.0, _dot(u1, u2))))
    dip = math.acos(max(-1.0, min(1.0, _dot(u2, u3))))
    return u1, u2, u3, flex, pip, dip


def _splay(u1: tuple, u2: tuple, u3: tuple) -> float:
    """The turn of the finger's flexion plane about the palm normal (+ toward the thumb). Its
    normal sums every bend's (the first against the palm normal), so that it is defined for a
    straight finger and for one bent at the MCP only."""
    n = [
        sum(c)
        for c in zip(_cross(u1, (1.0, 0.0, 0.0)), _cross(u1, u2), _cross(u2, u3), strict=True)
    ]
    return math.atan2(-n[2], n[1])


def finger_angles(pts) -> tuple[float, float, float, float]:
    """(MCP flexion, splay, PIP, DIP) radians of a finger from its (mcp, pip, dip, tip)
    keypoints in the palm frame (+x out of the palm, +z toward the fingers, +y toward the
    thumb). Exact for the hand model's fingers; hyperextension reads as positive bend."""
    u1, u2, u3, flex, pip, dip = _bends(pts)
    return flex, _splay(u1, u2, u3), pip, dip


class CurlMap:
    """The grasp-depth mapping of the retargeter's targets; see the module docstring.

    ``follow_deg``: (start, full) of the blend in human curl degrees; ``abd_gain``: robot
    abduction per radian of human splay; ``chains``: the robot's ``LeanChain`` per finger in
    mm; ``lower``, ``upper``: their joint limits per finger (rad).
    """

    def __init__(
        self,
        follow_deg: tuple[float, float],
        abd_gain: float,
        chains: dict[str, LeanChain],
        lower: dict[str, np.ndarray],
        upper: dict[str, np.ndarray],
    ):
        self.start, self.full = (math.radians(v) for v in follow_deg)
        self.abd_gain = float(abd_gain)
        self.chains = chains
        self.lower = {f: [float(v) for v in lower[f]] for f in CURL_FINGERS}
        self.upper = {f: [float(v) for v in upper[f]] for f in CURL_FINGERS}
        self.flex_gain = {
            f: [
                self.upper[f][j] / math.radians(h)
                for j, h in zip((0, 2, 3), HUMAN_FLEX_DEG, strict=True)
            ]
            for f in CURL_FINGERS
        }

    def weight(self, curl: float) -> float:
        """How much of a finger's targets follow the robot's points (0-1, smooth)."""
        s = (curl - self.start) / (self.full - self.start)
        if s <= 0.0:
            return 0.0
        if s >= 1.0:
            return 1.0
        return s * s * (3.0 - 2.0 * s)

    def robot_angles(self, finger: str, angles: tuple[float, float, float, float]) -> list[float]:
        """The robot's (mcp_flex, mcp_abd, pip, dip) for a person's finger angles, in limits."""
        flex, splay, pip, dip = angles
        g = self.flex_gain[finger]
        abd = self.abd_gain * (splay - math.radians(REST_SPLAY_DEG[finger]))
        q = [g[0] * flex, abd, g[1] * pip, g[2] * dip]
        lo, hi = self.lower[finger], self.upper[finger]
        return [min(max(v, a), b) for v, a, b in zip(q, lo, hi, strict=True)]

    def finger(self, finger: str, pts, pinch: float = 0.0) -> list | None:
        """The (mcp, pip, dip, tip) targets (mm) of one finger's scaled keypoints ``pts``, or
        None when the finger is not curled into the blend (its targets stay as they are).
        ``pinch``: the finger's pinch activation, which takes its share off the blend (a pinch
        is not a grasp: from ``ANCHOR_FULL`` on, its targets are the pinch anchors' alone)."""
        u1, u2, u3, flex, pip, dip = _bends(pts)
        w = self.weight(flex + pip + dip) * max(0.0, 1.0 - pinch / ANCHOR_FULL)
        if w == 0.0:
            return None
        angles = (flex, _splay(u1, u2, u3), pip, dip)
        origins = self.chains[finger].fk(self.robot_angles(finger, angles))[0]
        robot = [origins[k] for k in ROBOT_FRAMES]
        return [
            [(1.0 - w) * p[i] + w * r[i] for i in range(3)] for p, r in zip(pts, robot, strict=True)
        ]

    def apply(self, kp_mm: list, act: dict[str, float]) -> list:
        """The keypoints (mm, nested list, palm frame) with each deeply curled finger's
        targets moved (a new list when any is; ``kp_mm`` itself is left as it is); ``act``:
        the frame's pinch activations."""
        out = None
        for f in CURL_FINGERS:
            ids = DIGIT_KEYPOINTS[f]
            moved = self.finger(f, [kp_mm[k] for k in ids], act.get(f, 0.0))
            if moved is None:
                continue
            if out is None:
                out = list(kp_mm)
            for k, p in zip(ids, moved, strict=True):
                out[k] = p
        return kp_mm if out is None else out
