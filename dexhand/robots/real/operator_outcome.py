"""How an episode on the real hand ended: the operator says so with a key.

The real hand has no success rule to evaluate, so the operator judges: during lerobot-record,
``s`` (:data:`dexhand.lerobot_compat.OUTCOME_KEY`, beside lerobot's n / r / q) marks the
episode in progress successful, and its frames from then on carry ``next.success`` (the
feature ``dexhand_sim`` records from its rule, :mod:`dexhand.robots.sim.outcome`); an
episode never marked stays failed. ``dexhand keep-successful`` then keeps the marked ones.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dexhand.lerobot_compat import operator_marked_success
from dexhand.robots.sim.outcome import FEATURES, SUCCESS


class OperatorOutcome:
    """A robot's ``recorded_features`` / ``recorded_frame`` for the operator's outcome key."""

    @property
    def recorded_features(self) -> dict[str, dict[str, Any]]:
        return dict(FEATURES)

    def recorded_frame(self) -> dict[str, np.ndarray]:
        return {SUCCESS: np.array([operator_marked_success()])}
