"""The synthetic hand as a hand-pose source: an endless, seeded gesture stream (the demo's default).

Registered with :func:`dexhand.teleop.sources.register_source` as ``synthetic[:SEED]`` when
:mod:`dexhand.people` is imported (with the scene operator as ``operator[:SEED]``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from dexhand.people.synthetic_hand import SyntheticHand, SyntheticSequence
from dexhand.teleop.hand_pose import HandPose
from dexhand.teleop.keypoints import N_KEYPOINTS
from dexhand.teleop.streaming import pace

_NAN_KP = np.full((N_KEYPOINTS, 3), np.nan)


# -- synthetic hand ---------------------------------------------------------------------------
# SyntheticHand.sequence options a SyntheticSource passes on, and the source's own defaults:
# a slowly wobbling hand with 1 mm keypoint noise (the sequence's own are a still, exact hand).
_SEQUENCE_OPTIONS = ("fps", "hold_s", "transition_s", "camera", "motion", "noise_m")
_SOURCE_SEQUENCE = {"fps": 30.0, "motion": 0.3, "noise_m": 0.001}


class SyntheticSource:
    """Endless seeded gesture stream of a :class:`SyntheticHand` (keypoints in a camera frame).

    ``sequence`` options (``fps``, ``hold_s``, ``transition_s``, ``camera``, ``motion``,
    ``noise_m``) go to :meth:`SyntheticHand.sequence`. ``dropout`` is the probability that a
    frame is reported as not detected (NaN keypoints), to exercise lost-tracking handling;
    ``realtime`` paces ``read`` at ``fps``. ``label`` is the ground-truth gesture of the last
    frame read.
    """

    def __init__(
        self,
        seed: int = 0,
        hand: str = "right",
        dropout: float = 0.0,
        realtime: bool = False,
        gestures: list[str] | None = None,
        **sequence: Any,
    ) -> None:
        unknown = sorted(set(sequence) - set(_SEQUENCE_OPTIONS))
        if unknown:
            raise TypeError(f"SyntheticSource() got unexpected keyword arguments {unknown}")
        self.hand_model = SyntheticHand(seed=seed, hand=hand)
        self.hand = hand
        self._kw = {**_SOURCE_SEQUENCE, **sequence}
        self.fps = self._kw["fps"]
        self.dropout = dropout
        self.realtime = realtime
        self.gestures = gestures
        self.label: str | None = None
        self._seq: SyntheticSequence | None = None
        self._i = 0
        self._frame = 0
        self._t0 = 0.0

    def connect(self) -> None:
        order = self.hand_model.schedule(self.gestures, cycles=4)
        order.append(order[0])  # ends where it starts, so looping is seamless
        self._seq = self.hand_model.sequence(order, **self._kw)
        self._i = self._frame = 0
        self._t0 = time.monotonic()

    def read(self) -> HandPose | None:
        if self._seq is None:
            self.connect()
        assert self._seq is not None
        if self._i >= len(self._seq):  # loop the rendered cycles: deterministic
            self._i = 0
        if self.realtime:
            pace(self._t0, self._frame, self.fps)
        kp, self.label = self._seq.keypoints[self._i].copy(), self._seq.labels[self._i]
        stamp = self._frame / self.fps
        self._i += 1
        self._frame += 1
        if self.dropout > 0 and self.hand_model.rng.random() < self.dropout:
            return HandPose(_NAN_KP.copy(), self.hand, 0.0, stamp, detected=False)
        return HandPose(kp, self.hand, 1.0, stamp, timings_ms={"tracking": 0.0})

    def close(self) -> None:
        self._seq = None
