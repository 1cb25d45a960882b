"""The MediaPipe hand-keypoint vocabulary and the keypoints file format: the one place for both.

Every index into a (..., 21, 3) keypoint array is named here (the palm frame, the pinch
gates, the retargeter, the synthetic hand and the tests read them from this module), so a
change of keypoint model is a change of this file only.

Files: ``KP.npy`` holds (T, 21, 3) float metres in MediaPipe order (NaN rows where no hand
was detected); an optional ``KP.npy.json`` sidecar holds the metadata ``dexhand track``
writes (``fps``, ``detected``, ...).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

# MediaPipe's 21 hand landmarks, in its order.
KEYPOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "pinky_mcp", "pinky_pip", "pinky_dip", "pinky_tip",
)  # fmt: skip
N_KEYPOINTS = len(KEYPOINT_NAMES)
INDEX: dict[str, int] = {name: i for i, name in enumerate(KEYPOINT_NAMES)}

# The four keypoints of each digit from the palm outward: (cmc, mcp, ip, tip) for the thumb,
# (mcp, pip, dip, tip) for the fingers.
DIGITS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
FINGERS: tuple[str, ...] = DIGITS[1:]
DIGIT_KEYPOINTS: dict[str, tuple[int, int, int, int]] = {
    d: tuple(i for i, n in enumerate(KEYPOINT_NAMES) if n.startswith(d + "_"))  # type: ignore[misc]
    for d in DIGITS
}
TIPS: dict[str, int] = {d: ids[3] for d, ids in DIGIT_KEYPOINTS.items()}

WRIST = INDEX["wrist"]
THUMB_TIP = INDEX["thumb_tip"]
INDEX_MCP = INDEX["index_mcp"]
MIDDLE_MCP = INDEX["middle_mcp"]
PINKY_MCP = INDEX["pinky_mcp"]
# The hand-size path: wrist -> middle MCP -> PIP -> DIP -> tip (its length is pose-invariant).
SIZE_PATH: tuple[int, ...] = (WRIST, *DIGIT_KEYPOINTS["middle"])


def load_keypoints(path: str | Path) -> tuple[np.ndarray, dict[str, Any]]:
    """(T, 21, 3) float keypoints from ``path`` and its sidecar's metadata (``{}`` if none).

    Raises ``FileNotFoundError`` / ``ValueError`` naming the file for anything else.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: keypoints file not found")
    try:
        kp = np.load(path, allow_pickle=False)
    except ValueError as err:
        raise ValueError(f"{path}: not a numeric .npy array ({err})") from err
    if kp.ndim != 3 or kp.shape[1:] != (N_KEYPOINTS, 3):
        raise ValueError(f"{path}: expected keypoints of shape (T, 21, 3), got {kp.shape}")
    if not np.issubdtype(kp.dtype, np.number):
        raise ValueError(f"{path}: expected numbers, got dtype {kp.dtype}")
    side = path.with_name(path.name + ".json")
    meta = json.loads(side.read_text()) if side.is_file() else {}
    return kp.astype(float), meta


def thumb_tip_distances(kp: np.ndarray | list) -> dict[str, float] | dict[str, np.ndarray]:
    """Thumb-tip-to-fingertip distances (m), for index, middle, ring and pinky.

    A (21, 3) nested list takes the plain-float path (the per-frame pinch gates, where numpy's
    overhead would dominate); an array may be batched, (..., 21, 3).
    """
    if isinstance(kp, list):
        thumb = kp[THUMB_TIP]
        return {f: math.dist(kp[TIPS[f]], thumb) for f in FINGERS}
    kp = np.asarray(kp)
    thumb = kp[..., THUMB_TIP, :]
    return {f: np.linalg.norm(thumb - kp[..., TIPS[f], :], axis=-1) for f in FINGERS}
