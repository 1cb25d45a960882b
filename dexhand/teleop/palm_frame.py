"""The human palm frame from 21 MediaPipe keypoints, matching the robot's palm convention.

Public API (stable):

- ``palm_frame(keypoints, hand="right") -> (R, origin)``: ``R`` (..., 3, 3) has columns
  (x, y, z) expressed in the input frame, ``origin`` (..., 3) is the wrist. Axes: +z from the
  wrist toward the middle-finger MCP, +y toward the thumb side (index MCP minus pinky MCP,
  made orthogonal to z), +x = the palm normal pointing out of the palm.
  For a right hand ``R`` is a rotation (x = y cross z); for a left hand x is flipped so it
  still points out of the palm, which makes ``R`` a reflection (det -1): a left hand expressed
  in its palm frame looks exactly like a right hand, so it drives the (right) robot hand the
  same way.
- ``to_palm(keypoints, hand="right", scale=1.0) -> (..., 21, 3)``: keypoints in that frame,
  times ``scale``. Invariant to any rigid motion of the input (and, for a left hand, to
  mirroring it). The retargeter and the teleoperator call it once per frame.
- ``palm_size(keypoints) -> float | array``: wrist-to-middle-MCP length (m), a hand-size scale.
- ``palm_side(keypoints, hand="right") -> float | array``: the chirality measure: how far the
  digits beyond the knuckles lie in front of the palm (+x) of ``hand``'s palm frame, in palm
  sizes. +x is ``+-(y cross z)`` with y from the pinky to the index MCP and z from the wrist to
  the middle MCP, so its sign is the sign of the triple product of those two and the way the
  fingers and thumb curl: positive for a ``hand`` hand (flexion goes to the front of the palm,
  even an open hand is slightly curled), negative for the other hand.

NaN keypoints (and degenerate ones, e.g. the wrist on the middle MCP) give NaN outputs, no
exception, so a lost frame propagates as NaN, not garbage.

The axes are computed in plain floats, one frame at a time (:func:`_axes`): on the per-frame
path numpy's per-call overhead on 3-vectors costs several times the arithmetic; batches loop
over frames.
"""

from __future__ import annotations

import math

import numpy as np

from dexhand.teleop.hand_pose import check_hand
from dexhand.teleop.keypoints import (
    DIGIT_KEYPOINTS,
    INDEX_MCP,
    MIDDLE_MCP,
    N_KEYPOINTS,
    PINKY_MCP,
    WRIST,
)

_FRAME_POINTS = [WRIST, INDEX_MCP, MIDDLE_MCP, PINKY_MCP]
# The keypoints that flexion moves in front of the palm: beyond each digit's knuckle.
CURL_POINTS = tuple(i for ids in DIGIT_KEYPOINTS.values() for i in ids[2:])


def _check(keypoints: np.ndarray, hand: str) -> np.ndarray:
    kp = np.asarray(keypoints, dtype=float)
    if kp.shape[-2:] != (N_KEYPOINTS, 3):
        raise ValueError(f"keypoints must have shape (..., 21, 3), got {kp.shape}")
    check_hand(hand)
    return kp


def _inv(length_sq: float) -> float:
    """``1 / sqrt(length_sq)``; NaN for a zero (degenerate) or NaN length."""
    n = math.sqrt(length_sq)
    return 1.0 / n if n > 0.0 else math.nan


def _axes(kp: np.ndarray, hand: str, scale: float = 1.0) -> np.ndarray:
    """``scale * R`` (3, 3), columns x, y, z, for one frame of keypoints (21, 3)."""
    (w0, w1, w2), (i0, i1, i2), (m0, m1, m2), (p0, p1, p2) = kp[_FRAME_POINTS].tolist()
    z0, z1, z2 = m0 - w0, m1 - w1, m2 - w2
    n = _inv(z0 * z0 + z1 * z1 + z2 * z2)
    z0, z1, z2 = z0 * n, z1 * n, z2 * n
    a0, a1, a2 = i0 - p0, i1 - p1, i2 - p2  # toward the thumb, either hand
    d = a0 * z0 + a1 * z1 + a2 * z2
    y0, y1, y2 = a0 - d * z0, a1 - d * z1, a2 - d * z2
    n = _inv(y0 * y0 + y1 * y1 + y2 * y2)
    y0, y1, y2 = y0 * n, y1 * n, y2 * n
    sx = -1.0 if hand == "left" else 1.0  # a left hand: out of the palm again (a reflection)
    x0, x1, x2 = sx * (y1 * z2 - y2 * z1), sx * (y2 * z0 - y0 * z2), sx * (y0 * z1 - y1 * z0)
    rot = np.array([[x0, y0, z0], [x1, y1, z1], [x2, y2, z2]])
    if scale != 1.0:
        rot *= scale
    return rot


def palm_frame(keypoints: np.ndarray, hand: str = "right") -> tuple[np.ndarray, np.ndarray]:
    """Palm axes (columns x, y, z of ``R``) and origin (the wrist), in the input frame."""
    kp = _check(keypoints, hand)
    flat = kp.reshape(-1, N_KEYPOINTS, 3)
    rot = np.array([_axes(k, hand) for k in flat]).reshape(kp.shape[:-2] + (3, 3))
    return rot, kp[..., WRIST, :]


def to_palm(keypoints: np.ndarray, hand: str = "right", scale: float = 1.0) -> np.ndarray:
    """Keypoints (..., 21, 3) in the palm frame times ``scale`` (a left hand comes out as a
    right); rows: ``p^T R = (R^T p)^T``."""
    kp = _check(keypoints, hand)
    if kp.ndim == 2:
        return (kp - kp[WRIST]) @ _axes(kp, hand, scale)
    flat = kp.reshape(-1, N_KEYPOINTS, 3)
    out = np.empty_like(flat)
    for t, k in enumerate(flat):
        out[t] = (k - k[WRIST]) @ _axes(k, hand, scale)
    return out.reshape(kp.shape)


def palm_size(keypoints: np.ndarray) -> np.ndarray | float:
    """Wrist to middle-finger MCP distance (m)."""
    kp = np.asarray(keypoints, dtype=float)
    d = np.linalg.norm(kp[..., MIDDLE_MCP, :] - kp[..., WRIST, :], axis=-1)
    return float(d) if d.ndim == 0 else d


def palm_side(keypoints: np.ndarray, hand: str = "right") -> np.ndarray | float:
    """Mean +x of :data:`CURL_POINTS` in ``hand``'s palm frame, in palm sizes (NaN if lost).

    Measured on MediaPipe tracks of a real right hand: +0.38 (median over 621 frames, every
    frame positive, the lowest +0.11) as a right hand, -0.38 as a left; the synthetic hands'
    sequences +0.38..+0.42 (their open hand alone +0.10).
    """
    kp = _check(keypoints, hand)
    side = to_palm(kp, hand)[..., list(CURL_POINTS), 0].mean(axis=-1) / palm_size(kp)
    return float(side) if np.ndim(side) == 0 else side
