"""Branch continuity: what the retargeter guarantees between consecutive frames.

Every solve of a frame minimises the frame's TSV error E plus ``beta || q - q_prev ||^2`` from
the previous frame's solution, and a start from elsewhere (a seed-table point, a pinch's
restart from the open hand) is kept only when it ends lower on that same objective. So a
group's joints step by ``dq`` only when the step pays: ``E(q_prev) - E(q) >= beta |dq|^2`` in
that frame. Two equally good solutions never trade places, and a step is at most
``sqrt(E(q_prev) / beta)`` radians: the error the previous pose leaves in the new frame.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dexhand.teleop.retarget.config import load_retarget_config
from dexhand.teleop.retarget.retargeter import Retargeter
from dexhand.teleop.retarget.terms import add_terms

SLACK_MM2 = 1e-6  # round-off of the two evaluations


def _group_error(prob, x: list[float]) -> float:
    """The TSV error (mm^2) of a group's terms of this frame at joint angles ``x``."""
    x = np.clip(x, prob.lower, prob.upper).tolist()
    return add_terms(prob.terms, prob._kin(x), 0.0, [0.0] * len(x))


def _steps_and_gains(rt: Retargeter, keypoints: np.ndarray) -> list[tuple[float, float]]:
    """Per frame and group: (beta |dq|^2, E(q_prev) - E(q)), both mm^2, under that frame's
    terms."""
    out = []
    for kp in keypoints:
        q_prev = rt.q.copy()
        q = rt.retarget(kp)
        if not rt.info.detected:
            continue
        for group, _ in rt.builder.groups(rt.info.activations):
            prob, idx, _ = rt._group_data[group]
            before, after = [q_prev[i] for i in idx], [q[i] for i in idx]
            dq = np.clip(after, prob.lower, prob.upper) - np.clip(before, prob.lower, prob.upper)
            gain = _group_error(prob, before) - _group_error(prob, after)
            out.append((rt.cfg.beta * float(dq @ dq), gain))
    return out


@pytest.fixture(scope="module")
def video_steps(tracked_hand_video) -> list[tuple[float, float]]:
    kp, _ = tracked_hand_video
    cfg = dataclasses.replace(load_retarget_config(), max_time_ms=1e4)  # no load-dependent cut
    rt = Retargeter(cfg)
    rt.calibrate(kp[np.isfinite(kp).all(axis=(1, 2))])
    return _steps_and_gains(rt, kp)


def test_every_step_on_the_real_video_pays_for_itself(video_steps):
    """The guarantee on a real person's hand (621 frames: pinches, fists, folds). Measured:
    53 group steps above 45 deg, each gaining at least 1.16 times beta |dq|^2."""
    cost, gain = np.array(video_steps).T
    assert len(cost) > 1000 and (cost > 100.0 * np.radians(45) ** 2).sum() > 10  # big steps
    assert (gain >= cost - SLACK_MM2).all(), np.max(cost - gain)


def test_a_start_kept_although_worse_breaks_the_guarantee(tracked_hand_video, monkeypatch):
    """The mutation the test above catches: a seed start taken without comparing it."""
    from dexhand.teleop.retarget import solver

    def seeded_always(self, q0, deadline=None, seed=None, start=None):
        if seed is not None:
            start = seed(self._clip(q0))
        return original(self, q0, deadline, None, start)

    original = solver.GroupProblem.solve
    monkeypatch.setattr(solver.GroupProblem, "solve", seeded_always)
    kp, _ = tracked_hand_video
    cfg = dataclasses.replace(load_retarget_config(), max_time_ms=1e4)
    rt = Retargeter(cfg)
    rt.calibrate(kp[np.isfinite(kp).all(axis=(1, 2))])
    cost, gain = np.array(_steps_and_gains(rt, kp[:200])).T
    assert (gain < cost - 1.0).any()
