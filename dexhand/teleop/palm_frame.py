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
- ``to_palm(keypoints, hand="right") -> (..., 21, 3)``: keypoints in that frame. Invariant to
  any rigid motion of the input (and, for a left hand, to mirroring it).
- ``palm_size(keypoints) -> float | array``: wrist-to-middle-MCP length (m), a hand-size scale.

NaN keypoints give NaN outputs (no exception), so a lost frame propagates as NaN, not garbage.
"""

from __future__ import annotations

import numpy as np

WRIST, INDEX_MCP, MIDDLE_MCP, PINKY_MCP = 0, 5, 9, 17


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / n


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` for (..., 3) arrays, without its per-call overhead (it runs every frame)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def _check(keypoints: np.ndarray, hand: str) -> np.ndarray:
    kp = np.asarray(keypoints, dtype=float)
    if kp.shape[-2:] != (21, 3):
        raise ValueError(f"keypoints must have shape (..., 21, 3), got {kp.shape}")
    if hand not in ("right", "left"):
        raise ValueError(f"hand must be 'right' or 'left', got {hand!r}")
    return kp


def palm_frame(keypoints: np.ndarray, hand: str = "right") -> tuple[np.ndarray, np.ndarray]:
    """Palm axes (columns x, y, z of ``R``) and origin (the wrist), in the input frame."""
    kp = _check(keypoints, hand)
    origin = kp[..., WRIST, :]
    z = _unit(kp[..., MIDDLE_MCP, :] - origin)
    across = kp[..., INDEX_MCP, :] - kp[..., PINKY_MCP, :]  # toward the thumb, either hand
    y = _unit(across - np.sum(across * z, axis=-1, keepdims=True) * z)
    x = _cross(y, z)
    if hand == "left":
        x = -x  # out of the palm again; the frame becomes a reflection
    return np.stack([x, y, z], axis=-1), origin


def to_palm(keypoints: np.ndarray, hand: str = "right") -> np.ndarray:
    """Keypoints (..., 21, 3) expressed in the palm frame (a left hand comes out as a right)."""
    kp = _check(keypoints, hand)
    rot, origin = palm_frame(kp, hand)
    return (kp - origin[..., None, :]) @ rot  # rows: p^T R = (R^T p)^T


def palm_size(keypoints: np.ndarray) -> np.ndarray | float:
    """Wrist to middle-finger MCP distance (m)."""
    kp = np.asarray(keypoints, dtype=float)
    d = np.linalg.norm(kp[..., MIDDLE_MCP, :] - kp[..., WRIST, :], axis=-1)
    return float(d) if d.ndim == 0 else d
