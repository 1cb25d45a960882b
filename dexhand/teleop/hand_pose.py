"""The one interface every human-hand-pose source yields, and the source protocol."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

Handedness = Literal["right", "left"]


def check_hand(hand: str, name: str = "hand") -> Handedness:
    """``hand`` if it is "right" or "left", else a ValueError naming the option ``name``."""
    if hand not in ("right", "left"):
        raise ValueError(f"{name} must be 'right' or 'left', got {hand!r}")
    return hand  # type: ignore[return-value]


@dataclass
class HandPose:
    """One frame of a tracked human hand.

    ``keypoints`` are (21, 3) metres in MediaPipe order (:mod:`dexhand.teleop.keypoints`), in
    any rigid frame (the retargeter builds its own palm frame from them); they are NaN when
    ``detected`` is False.
    """

    keypoints: np.ndarray
    handedness: Handedness
    confidence: float
    timestamp: float  # seconds, monotonic within a source
    detected: bool = True
    timings_ms: dict[str, float] = field(default_factory=dict)  # e.g. capture, tracking
    # The camera frame (H, W, 3) RGB and the 21 landmarks on it (pixels, NaN if none), kept
    # by camera sources only when asked (``keep_image``): what the operator view shows.
    image: np.ndarray | None = None
    image_points: np.ndarray | None = None
    # time.perf_counter() when the frame came from the camera or file (camera sources): where
    # the glass-to-servo latency starts (benchmarks/bench_latency.py)
    captured_at: float | None = None


class HandPoseSource(Protocol):
    """A stream of :class:`HandPose`; ``read`` returns None when the stream has ended."""

    def connect(self) -> None: ...

    def read(self) -> HandPose | None: ...

    def close(self) -> None: ...
