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
wholly from ``curl_follow_deg[1]`` on. A finger near the thumb is spared
(:meth:`CurlMap.spared`): its pinch activation's share (all of it from ``ANCHOR_FULL``: a
pinch's targets are the pinch anchors') or, if more, the pinch's distance gate on its tip and
the thumb tip is taken off the blend, so a pinch in the making, a loose "O" and a thumb resting
on curled fingers keep their fingertip targets (the blend would bring the robot's fingertip onto
the robot's thumb). Below the ramp nothing changes. On the real ASL development photos the
straight fingers curl 53-78 degrees at their 95th percentiles (per handshape and finger), the
pinching fingers 92-164 (5-95 %) and the fingers curled under a resting thumb 125-228. The
default ramp, 90-140 degrees, starts above the straight fingers and follows the person wholly
before a grasp closes (a grasp_hold plan's pre-shape is 140-200 degrees of a person's curl).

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
from dexhand.teleop.keypoints import DIGIT_KEYPOINTS, TIPS
from dexhand.teleop.pinch import _ramp_down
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


def _smoothstep(s: float) -> float:
    s = min(1.0, max(0.0, s))
    return s * s * (3.0 - 2.0 * s)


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
    mm; ``lower``, ``upper``: their joint limits per finger (rad); ``near``: the pinch's
    distance gate (thumb tip to fingertip over the hand size: whole below the first, none
    above the second), which spares a finger near the thumb.
    """

    def __init__(
        self,
        follow_deg: tuple[float, float],
        abd_gain: float,
        chains: dict[str, LeanChain],
        lower: dict[str, np.ndarray],
        upper: dict[str, np.ndarray],
        near: tuple[float, float] = (0.20, 0.27),
    ):
        self.start, self.full = (math.radians(v) for v in follow_deg)
        self.near_full, self.near_zero = near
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
        return _smoothstep((curl - self.start) / (self.full - self.start))

    def spared(self, kp_mm: list, act: dict[str, float], size_mm: float) -> dict[str, float]:
        """Per finger, the share of the blend taken off (0-1): its pinch activation's (whole
        from ``ANCHOR_FULL``) or, if more, the pinch's distance gate on its tip and the thumb
        tip (a finger curled near the thumb is a pinch in the making or a loose "O", whose
        robot fingertip the blend would bring onto the robot's thumb), ``size_mm`` the hand
        size in the keypoints' units."""
        return {f: self._spare(f, kp_mm, act, size_mm) for f in CURL_FINGERS}

    def _spare(self, finger: str, kp_mm: list, act: dict[str, float], size_mm: float) -> float:
        d = math.dist(kp_mm[TIPS[finger]], kp_mm[TIPS["thumb"]]) / size_mm
        near = _ramp_down(d, self.near_full, self.near_zero)  # the pinch's own distance gate
        return max(min(1.0, act.get(finger, 0.0) / ANCHOR_FULL), near)

    def robot_angles(self, finger: str, angles: tuple[float, float, float, float]) -> list[float]:
        """The robot's (mcp_flex, mcp_abd, pip, dip) for a person's finger angles, in limits."""
        flex, splay, pip, dip = angles
        g = self.flex_gain[finger]
        abd = self.abd_gain * (splay - math.radians(REST_SPLAY_DEG[finger]))
        q = [g[0] * flex, abd, g[1] * pip, g[2] * dip]
        lo, hi = self.lower[finger], self.upper[finger]
        return [min(max(v, a), b) for v, a, b in zip(q, lo, hi, strict=True)]

    def finger(self, finger: str, pts, spare: float = 0.0) -> list | None:
        """The (mcp, pip, dip, tip) targets (mm) of one finger's scaled keypoints ``pts``, or
        None when the finger is not curled into the blend (its targets stay as they are).
        ``spare``: the share taken off the blend (:meth:`spared`: a pinch is not a grasp)."""
        bends = _bends(pts)
        return self._blend(finger, pts, bends, self.weight(sum(bends[3:])) * (1.0 - spare))

    def _blend(self, finger: str, pts, bends: tuple, w: float) -> list | None:
        if w == 0.0:
            return None
        u1, u2, u3, flex, pip, dip = bends
        angles = (flex, _splay(u1, u2, u3), pip, dip)
        origins = self.chains[finger].fk(self.robot_angles(finger, angles))[0]
        robot = [origins[k] for k in ROBOT_FRAMES]
        return [
            [(1.0 - w) * p[i] + w * r[i] for i in range(3)] for p, r in zip(pts, robot, strict=True)
        ]

    def apply(self, kp_mm: list, act: dict[str, float], size_mm: float) -> list:
        """The keypoints (mm, nested list, palm frame) with each deeply curled finger's
        targets moved (a new list when any is; ``kp_mm`` itself is left as it is); ``act``:
        the frame's pinch activations, ``size_mm`` the hand size (scaled, mm)."""
        out = None
        for f in CURL_FINGERS:
            ids = DIGIT_KEYPOINTS[f]
            pts = [kp_mm[k] for k in ids]
            bends = _bends(pts)
            w = self.weight(bends[3] + bends[4] + bends[5])
            if w == 0.0:  # the spare only for a finger in the ramp (most frames have none)
                continue
            moved = self._blend(f, pts, bends, w * (1.0 - self._spare(f, kp_mm, act, size_mm)))
            if moved is None:
                continue
            if out is None:
                out = list(kp_mm)
            for k, p in zip(ids, moved, strict=True):
                out[k] = p
        return kp_mm if out is None else out
