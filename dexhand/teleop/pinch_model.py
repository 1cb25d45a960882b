"""The pinch shape score: a two-layer perceptron on one finger's geometry, fitted on real hands.

:mod:`dexhand.teleop.pinch` asks, for a finger that passes the distance and nearest gates,
whether the hand is shaped like a pinch of that finger. The answer is a logit from a small
network (``inputs`` -> ``tanh`` hidden layer -> one output), whose weights live in a JSON file
next to the retargeting preset and are written by ``scripts/fit_pinch_model.py`` from the real
tracked photos. Numpy only: one frame costs two small matrix products.

Explainable: :meth:`ShapeModel.shares` says how much each input moved this frame's logit
(the logit minus the logit with that input at its training mean).
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

PRESETS = Path(__file__).resolve().parents[1] / "configs" / "retarget"
DEFAULT_MODEL = "pinch_shape_model.json"

# The hand's shape around the contact (pinch.py documents each), then the palm-frame positions
# of the finger's PIP, DIP and tip, the thumb's IP and the little fingertip relative to the
# thumb tip (over the hand size), then which finger is asked about.
GEOMETRY_POINTS = ("pip", "dip", "tip", "thumb_ip", "pinky_tip")
INPUTS: tuple[str, ...] = (
    "margin", "reach", "rival_reach", "behind", "extension",
    *(f"{p}_{a}" for p in GEOMETRY_POINTS for a in "xyz"),
    "is_middle", "is_ring",
)  # fmt: skip


@dataclass(frozen=True, eq=False)
class ShapeModel:
    """``logit = w2 . tanh(w1 @ ((x - mean) / scale) + b1) + b2`` for inputs named ``inputs``."""

    inputs: tuple[str, ...]
    mean: np.ndarray  # (n,)
    scale: np.ndarray  # (n,)
    w1: np.ndarray  # (hidden, n)
    b1: np.ndarray  # (hidden,)
    w2: np.ndarray  # (hidden,)
    b2: float

    def logit(self, x: Sequence[float]) -> float:
        z = (np.asarray(x, float) - self.mean) / self.scale
        return float(self.w2 @ np.tanh(self.w1 @ z + self.b1) + self.b2)

    def shares(self, x: Sequence[float]) -> dict[str, float]:
        """Per input: this logit minus the logit with that input at its training mean."""
        x = np.asarray(x, float)
        z = (x - self.mean) / self.scale
        base = self.w1 @ z + self.b1
        full = float(self.w2 @ np.tanh(base) + self.b2)
        # the input at its mean: its column's contribution z_i * w1[:, i] leaves the sum
        without = np.tanh(base[:, None] - self.w1 * z[None, :])  # (hidden, n)
        return dict(zip(self.inputs, (full - (self.w2 @ without + self.b2)).tolist(), strict=True))

    def to_dict(self) -> dict:
        return {
            "inputs": list(self.inputs),
            **{k: getattr(self, k).round(6).tolist() for k in ("mean", "scale", "w1", "b1", "w2")},
            "b2": round(self.b2, 6),
        }

    def save(self, path: Path, note: str = "") -> None:
        data = {"note": note, **self.to_dict()} if note else self.to_dict()
        Path(path).write_text(json.dumps(data, indent=1) + "\n")


def model_path(name: str) -> Path:
    """A model file: a path, or a name in the packaged presets folder."""
    path = Path(name)
    return path if path.is_absolute() or path.exists() else PRESETS / name


_FITTED: dict[str, ShapeModel] = {}  # models fitted in this process (the fit script's folds)


def remember(model: ShapeModel) -> str:
    """A name under which :func:`load_shape_model` returns ``model`` (no file written)."""
    name = f"<fitted {len(_FITTED)}>"
    _FITTED[name] = model
    return name


def load_shape_model(name: str = DEFAULT_MODEL) -> ShapeModel:
    """The model in ``name`` (see :func:`model_path`); a bad file is a ``ValueError`` naming it."""
    return _FITTED[name] if name in _FITTED else _load_file(name)


@functools.lru_cache(maxsize=8)
def _load_file(name: str) -> ShapeModel:
    path = model_path(name)
    try:
        data = json.loads(path.read_text())
        inputs = tuple(data["inputs"])
        arrays = {k: np.asarray(data[k], float) for k in ("mean", "scale", "w1", "b1", "w2")}
        b2 = float(data["b2"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"pinch shape model {path}: unreadable ({err})") from err
    n, hidden = len(inputs), arrays["b1"].shape[0] if arrays["b1"].ndim == 1 else -1
    shapes = {"mean": (n,), "scale": (n,), "w1": (hidden, n), "b1": (hidden,), "w2": (hidden,)}
    bad = [k for k, s in shapes.items() if arrays[k].shape != s]
    finite = all(np.isfinite(a).all() for a in arrays.values()) and math.isfinite(b2)
    if inputs != INPUTS or bad or not finite or (arrays["scale"] <= 0).any():
        raise ValueError(
            f"pinch shape model {path}: want inputs {list(INPUTS)}, finite weights of shapes "
            f"{shapes} and scales > 0" + (f" (not: {', '.join(bad)})" if bad else "")
        )
    return ShapeModel(inputs, b2=b2, **arrays)
