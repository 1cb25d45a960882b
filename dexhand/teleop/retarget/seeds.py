"""Global starts for the group solves: a coarse grid of each chain's joint space.

When a warm start looks poor (objective above ``cfg.seed_above``), a solve also tries the
best grid point of the chain's own objective (:class:`SeedTable`) and keeps the better start.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from dexhand.robots.model.kinematics import ChainKinematics
from dexhand.teleop.retarget.config import PHALANX, RetargetConfig
from dexhand.teleop.retarget.terms import MM, TIP_FRAME

if TYPE_CHECKING:
    from dexhand.teleop.retarget.solver import GroupProblem


class SeedTable:
    """A grid over one chain's joint space with its weighted TSV features, for global starts.

    The features are the robot side of
    :meth:`~dexhand.teleop.retarget.terms.TermBuilder.chain_terms` times sqrt(weight), so
    ``|| features - targets ||^2 + beta || q - q_prev ||^2`` is exactly the chain's objective
    at each grid point: the lookup returns the best grid point of that very objective. It is
    computed as one matrix-vector product, ``const - 2 [F, beta Q] [t; q_prev]`` plus the
    grid points' squared norms (the terms constant over the grid are dropped).
    """

    def __init__(
        self, chain: ChainKinematics, frames_b: list[int], weights: list[float], steps: int = 8
    ):
        axes = [np.linspace(lo, hi, steps) for lo, hi in zip(chain.lower, chain.upper, strict=True)]
        self.q = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 4)
        pts = MM * chain.frames(self.q)[..., :3, 3]  # (N, 5, 3)
        tip = pts[:, TIP_FRAME]
        feats = []
        for fb, w in zip(frames_b, weights, strict=True):
            base = 0.0 if fb < 0 else pts[:, fb]
            feats.append(math.sqrt(w) * (tip - base))
        self.features = np.concatenate(feats, axis=1)
        self.sqrt_w = np.repeat(np.sqrt(weights), 3)
        self.n_terms = len(weights)
        self._fq = np.ascontiguousarray(np.concatenate([self.features, self.q], axis=1))
        self._f_norm = np.einsum("ij,ij->i", self.features, self.features)
        self._q_norm = np.einsum("ij,ij->i", self.q, self.q)
        self._beta: float | None = None
        self._norm = self._f_norm

    def lookup(self, targets: np.ndarray, q_prev: np.ndarray, beta: float) -> np.ndarray:
        """The grid point minimising the chain objective for TSV ``targets`` (n_terms * 3)."""
        if beta != self._beta:
            self._beta, self._norm = beta, self._f_norm + beta * self._q_norm
        v = np.concatenate([self.sqrt_w * targets, beta * np.asarray(q_prev, float)])
        cost = self._norm - 2.0 * (self._fq @ v)
        return self.q[int(np.argmin(cost))]


class Seeder:
    """The seed tables of the chains (each built on first use) and the groups' seed functions."""

    def __init__(self, cfg: RetargetConfig, kin: dict[str, ChainKinematics]):
        self.cfg = cfg
        self.kin = kin
        self._tables: dict[str, SeedTable] = {}

    def table(self, name: str) -> SeedTable:
        table = self._tables.get(name)
        if table is None:
            frames_b = [-1] + [PHALANX[p][0] for p in self.cfg.phalanx] * (
                self.cfg.phalanx_weight > 0
            )
            w = self.cfg.thumb_weight if name == "thumb" else 1.0
            weights = [w * self.cfg.palm_weight] + [w * self.cfg.phalanx_weight] * (
                len(frames_b) - 1
            )
            table = SeedTable(self.kin[name], frames_b, weights, self.cfg.seed_steps)
            self._tables[name] = table
        return table

    def seed_fn(
        self, group: tuple[str, ...], prob: GroupProblem
    ) -> Callable[[list[float]], list[float]] | None:
        """Seeds for the group's seedable chains from their tables; other chains keep q0.

        The seed reads the problem's current terms when called (so one closure per group).
        """
        chains = [(i, n) for i, n in enumerate(group) if n in self.cfg.seed_chains]
        if not chains:
            return None

        def seed(x0: list[float]) -> list[float]:
            x = list(x0)
            for i, n in chains:
                table = self.table(n)
                own = [t for t in prob.terms if t.slot_a == i and t.slot_b in (-1, i)]
                own = own[: table.n_terms]  # the chain's own come first (then any holds)
                targets = np.array([(t.tx, t.ty, t.tz) for t in own]).ravel()
                q = table.lookup(targets, np.asarray(x0[4 * i : 4 * i + 4]), self.cfg.beta)
                x[4 * i : 4 * i + 4] = q.tolist()
            return x

        return seed
