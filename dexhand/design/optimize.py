"""``design optimize``'s search: SciPy differential evolution over the design space, on a budget.

The optimiser is :func:`scipy.optimize.differential_evolution` (seeded, Latin-hypercube start,
the packaged default placed in the first population, no gradient polish) over
:class:`~dexhand.design.space.DesignSpace`'s variables within their bounds; it minimises
:func:`dexhand.design.objectives.score` of each candidate on the training recordings
(:func:`training_motions`: every 3rd frame of the shared video and three synthetic hands of
0.88, 1.0 and 1.12 times the mean size). The search stops when the time budget
(``minutes``) or ``max_evals`` is spent; the best design evaluated so far is the result, so
it is never worse than the default on this objective. Every candidate is rounded and clipped
to the bounds before it is evaluated (:meth:`DesignSpace.clip_round`), so no evaluated or
returned design leaves them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.optimize import Bounds, differential_evolution

from dexhand.design.objectives import (
    Motion,
    evaluate,
    real_motion,
    retarget_config,
    score,
    synthetic_motions,
)
from dexhand.design.space import DesignSpace
from dexhand.robots.model.hand_config import HandConfig

REPO = Path(__file__).resolve().parents[2]
VIDEO = REPO.parent / "shared" / "data" / "human_hand_video.mp4"
KEYPOINTS_CACHE = REPO / "outputs" / "keypoints" / "human_hand_video.npy"
LABELS = REPO / "dexhand" / "configs" / "retarget" / "human_hand_video_labels.yaml"
DEFAULT_MINUTES = 5.0  # the command's default budget (a loaded 2-core CPU: ~150-300 designs)
# Every frame of the video, as the report: the retargeter starts each frame from the last
# solution, so a strided copy settles on other branches (a design scored 4 % thumb-limit
# saturation on every 3rd frame and 28 % on all of them).
TRAIN_STRIDE = 1
POPSIZE = 2  # differential evolution's population, times the number of variables


class BudgetSpent(Exception):
    """Raised inside the objective to end the search when the budget is spent."""


def video_keypoints(video: Path = VIDEO, cache: Path = KEYPOINTS_CACHE) -> np.ndarray:
    """The shared video's MediaPipe keypoints (T, 21, 3), tracked once and cached under outputs/."""
    if cache.is_file():
        return np.load(cache).astype(float)
    if not video.is_file():
        raise FileNotFoundError(f"{video}: the shared video is missing (and no cache at {cache})")
    from dexhand.teleop.tracking import track_video, write_keypoints

    kp, meta = track_video(video, model_complexity=1, progress=True)
    cache.parent.mkdir(parents=True, exist_ok=True)
    write_keypoints(cache, kp, meta)
    return np.asarray(kp, float)


def video_labels(path: Path = LABELS) -> dict[str, Any]:
    """The hand-labelled gesture ranges of the shared video."""
    return yaml.safe_load(path.read_text())


def training_motions(keypoints: np.ndarray | None, seed: int = 0) -> list[Motion]:
    """The optimiser's recordings: the video at :data:`TRAIN_STRIDE` and three synthetic sizes."""
    motions = synthetic_motions((0.88, 1.0, 1.12), seed=seed, hold_s=0.4, transition_s=0.3)
    if keypoints is not None:
        motions.insert(0, real_motion(keypoints, video_labels(), TRAIN_STRIDE))
    return motions


@dataclass
class Evaluation:
    """One evaluated design."""

    x: np.ndarray
    score: dict[str, float]
    metrics: dict[str, Any]
    seconds: float


@dataclass
class SearchResult:
    """The search's outcome: the default's and the best design's evaluations, and the history."""

    space: DesignSpace
    default: Evaluation
    best: Evaluation
    history: list[float] = field(default_factory=list)  # the score of each evaluation, in order
    designs: list[np.ndarray] = field(default_factory=list)  # each evaluated design, in order
    seconds: float = 0.0
    stopped: str = ""
    seed: int = 0
    budget_minutes: float = 0.0

    @property
    def evaluations(self) -> int:
        return len(self.history)

    def summary(self) -> dict[str, Any]:
        """What the design file's header and the command print."""
        return {
            "optimiser": "scipy.optimize.differential_evolution",
            "seed": self.seed,
            "budget_minutes": self.budget_minutes,
            "seconds": round(self.seconds, 1),
            "evaluations": self.evaluations,
            "stopped": self.stopped,
            "score_default": round(self.default.score["total"], 4),
            "score_best": round(self.best.score["total"], 4),
            "variables": self.space.describe(self.best.x),
        }


class DesignProblem:
    """The objective of the search: a design vector -> its score (every call recorded)."""

    def __init__(
        self,
        space: DesignSpace,
        motions: list[Motion],
        workspace_samples: int = 20_000,
        deadline: float = float("inf"),
        max_evals: int | None = None,
        on_eval: Callable[[Evaluation, Evaluation], None] | None = None,
    ):
        self.space, self.motions = space, motions
        self.workspace_samples = workspace_samples
        self.cfg = retarget_config()
        self.deadline, self.max_evals, self.on_eval = deadline, max_evals, on_eval
        self.history: list[float] = []
        self.designs: list[np.ndarray] = []  # every evaluated design, rounded and clipped
        self.reference: dict[str, Any] | None = None
        self.default = self.run(space.default_vector())
        self.reference = self.default.metrics
        self.default.score = score(self.default.metrics, self.reference)
        self.best = self.default

    def run(self, x: np.ndarray) -> Evaluation:
        """Evaluate design ``x`` (rounded and clipped to the bounds first)."""
        start = time.perf_counter()
        x = self.space.clip_round(x)
        metrics = evaluate(self.space.config(x), self.motions, self.workspace_samples, self.cfg)
        ev = Evaluation(x, score(metrics, self.reference), metrics, time.perf_counter() - start)
        self.history.append(ev.score["total"])
        self.designs.append(x)
        return ev

    def __call__(self, x: np.ndarray) -> float:
        if time.perf_counter() >= self.deadline:
            raise BudgetSpent("time")
        if self.max_evals is not None and len(self.history) >= self.max_evals:
            raise BudgetSpent("evaluations")
        ev = self.run(x)
        if ev.score["total"] < self.best.score["total"]:
            self.best = ev
        if self.on_eval:
            self.on_eval(ev, self.best)
        return ev.score["total"]


def search(
    motions: list[Motion],
    seed: int = 0,
    minutes: float = DEFAULT_MINUTES,
    max_evals: int | None = None,
    link_lengths: bool = False,
    workspace_samples: int = 20_000,
    progress: bool = True,
    joint_zeros: bool = False,
    start_from: HandConfig | None = None,
) -> SearchResult:
    """Search the design space on ``motions`` for ``minutes`` (or ``max_evals`` designs);
    ``start_from``: a design (e.g. an earlier search's) placed in the first population beside the
    default, so a search can continue from it."""
    if not minutes > 0:
        raise ValueError(f"the budget must be a positive number of minutes, got {minutes!r}")
    if max_evals is not None and max_evals < 1:
        raise ValueError(f"max_evals must be >= 1, got {max_evals}")
    from tqdm import tqdm

    space = DesignSpace(link_lengths=link_lengths, joint_zeros=joint_zeros)
    start = time.perf_counter()
    total = max_evals if max_evals is not None else None
    bar = tqdm(total=total, desc="design", unit="design", disable=not progress)

    def on_eval(ev: Evaluation, best: Evaluation) -> None:
        bar.update(1)
        left = max(0.0, minutes * 60 - (time.perf_counter() - start))
        bar.set_postfix(best=f"{best.score['total']:.2f}", left=f"{left:.0f}s", refresh=False)

    problem = DesignProblem(
        space, motions, workspace_samples, start + 60.0 * minutes, max_evals, on_eval
    )
    bar.update(1)
    stopped = "converged"
    try:
        differential_evolution(
            problem,
            Bounds(space.lower, space.upper),
            seed=seed,
            x0=space.default_vector() if start_from is None else space.vector_of(start_from),
            popsize=POPSIZE,
            init="latinhypercube",
            maxiter=10_000,
            tol=0.0,
            polish=False,
            updating="immediate",
        )
    except BudgetSpent as why:
        stopped = f"budget ({why})"
    finally:
        bar.close()
    return SearchResult(
        space,
        problem.default,
        problem.best,
        list(problem.history),
        list(problem.designs),
        time.perf_counter() - start,
        stopped,
        seed,
        minutes,
    )
