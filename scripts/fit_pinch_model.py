"""Fit the pinch shape score (teleop/pinch.py) on real tracked hands; print its cross-validation.

    .venv/bin/python scripts/fit_pinch_model.py [--write]

Data: the ASL development photos (``../shared/data/asl_dev``, tracked and cached by
:mod:`dexhand.teleop.asl_photos`), the last ``FRAMES`` frames of each photo's hold, one row
per (frame, finger) that passes the distance and nearest gates; label 1 when the photo is
that finger's pinch (ASL 9, 8, 7). The synthetic handshapes (seeds 0-39, as drawn and as a
tracker reports them) add rows with a total weight of ``SYNTHETIC_WEIGHT`` of the real ones,
so that the pinches the photos lack (the other fingers tucked, tips a few mm apart) count.

Model: an L2-regularised logistic regression (Newton steps, numpy) on the standardised
features, written back in each feature's own units. Cross-validation: ``FOLDS`` folds of
different photos (every frame of a photo in one fold); per digit, the share of photos whose
last frame has the right fingers at activation >= 0.5 and no other (the classifier, before
the retargeter). ``--write`` puts the weights into ``configs/retarget/default.yaml``.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np

from dexhand.teleop import asl_photos
from dexhand.teleop.pinch import (
    PINCH_FINGERS,
    SHAPE_FEATURES,
    PinchThresholds,
    hand_size,
    pinch_gates,
    shape_features,
)

CONFIG = Path(__file__).resolve().parents[1] / "dexhand" / "configs" / "retarget" / "default.yaml"
FRAMES = 4  # the last frames of each photo's hold
FOLDS = 5
L2 = 0.1
SYNTHETIC_WEIGHT = 3.0
SYNTHETIC_SEEDS = range(40)  # the tests use seeds 100-111


def _rows(kp: np.ndarray, label: str | None, size: float, th: PinchThresholds):
    """(features, y) of the fingers of one frame that pass the distance and nearest gates."""
    for f in PINCH_FINGERS:
        g = pinch_gates(kp, f, th, size)
        if g["distance"] > 0.0 and g["nearest"] > 0.0:
            feats = shape_features(kp, f, size)
            yield [feats[n] for n in SHAPE_FEATURES], float(label == f)


def real_rows(th: PinchThresholds):
    paths, digits = asl_photos.photo_set()
    kp = asl_photos.tracked(paths)
    size = float(np.median([hand_size(k) for k in kp.reshape(-1, 21, 3)]))  # as --calibrate
    X, y, photo = [], [], []
    for i, d in enumerate(digits):
        for k in kp[i, -FRAMES:]:
            for x, lab in _rows(k, asl_photos.EXPECTED[int(d)], size, th):
                X.append(x), y.append(lab), photo.append(i)
    return np.array(X), np.array(y), np.array(photo), kp, digits, size


def synthetic_rows(th: PinchThresholds):
    from dexhand.people.synthetic_hand import GESTURES, HANDSHAPES, PINCH_LABEL, SyntheticHand
    from dexhand.people.synthetic_handshapes import tracked_keypoints

    X, y = [], []
    for seed in SYNTHETIC_SEEDS:
        hand = SyntheticHand(seed=seed)
        rng = np.random.default_rng([seed, 26])
        size = hand_size(hand.keypoints("open"))
        for g in GESTURES + HANDSHAPES:
            for uncurl in ((1.0, 1.0), (0.7, 1.0), (0.7, 1.0)):
                kp = tracked_keypoints(hand, g, rng, noise_m=0.002, uncurl=uncurl)
                for x, lab in _rows(kp, PINCH_LABEL[g], size, th):
                    X.append(x), y.append(lab)
    return np.array(X), np.array(y)


def fit(X: np.ndarray, y: np.ndarray, w_row: np.ndarray, l2: float = L2) -> np.ndarray:
    """Logistic regression weights (features..., bias) in the features' own units."""
    mu, sd = X.mean(0), X.std(0)
    Z = np.c_[(X - mu) / sd, np.ones(len(X))]
    w = np.zeros(Z.shape[1])
    reg = l2 * np.r_[np.ones(len(w) - 1), 0.0]
    for _ in range(50):
        p = 1.0 / (1.0 + np.exp(-Z @ w))
        grad = Z.T @ (w_row * (p - y)) + reg * w
        hess = Z.T @ (Z * (w_row * p * (1 - p))[:, None]) + np.diag(reg)
        step = np.linalg.solve(hess, grad)
        w -= step
        if np.abs(step).max() < 1e-9:
            break
    raw = w[:-1] / sd
    return np.r_[raw, w[-1] - raw @ mu]


def thresholds(w: np.ndarray, base: PinchThresholds) -> PinchThresholds:
    named = {f"w_{n}": round(float(v), 3) for n, v in zip(SHAPE_FEATURES, w[:-1], strict=True)}
    fields = {k: getattr(base, k) for k in base.__dataclass_fields__}
    return PinchThresholds(**(fields | named | {"shape_bias": round(float(w[-1]), 3)}))


def photo_right(th: PinchThresholds, kp: np.ndarray, digits: np.ndarray, size: float) -> list:
    from dexhand.teleop.pinch import pinch_activations

    right = []
    for k, d in zip(kp[:, -1], digits, strict=True):
        act = pinch_activations(k, th, size)
        on = {f for f, a in act.items() if a >= 0.5}
        want = asl_photos.EXPECTED[int(d)]
        right.append(on == ({want} if want != "none" else set()))
    return right


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="write the weights into the config")
    args = ap.parse_args()
    base = PinchThresholds()
    Xr, yr, photo, kp, digits, size = real_rows(base)
    Xs, ys = synthetic_rows(base)
    ws = np.full(len(ys), SYNTHETIC_WEIGHT * len(yr) / max(len(ys), 1))
    print(f"rows: {len(yr)} real ({int(yr.sum())} pinch), {len(ys)} synthetic", file=sys.stderr)
    folds = np.random.default_rng(1).permutation(len(digits)) % FOLDS
    right = np.zeros(len(digits), bool)
    for k in range(FOLDS):
        train = folds[photo] != k
        X, y = np.r_[Xr[train], Xs], np.r_[yr[train], ys]
        w = fit(X, y, np.r_[np.ones(train.sum()), ws])
        test = folds == k
        right[test] = photo_right(thresholds(w, base), kp[test], digits[test], size)
    w = fit(np.r_[Xr, Xs], np.r_[yr, ys], np.r_[np.ones(len(yr)), ws])
    th = thresholds(w, base)
    full = np.array(photo_right(th, kp, digits, size))
    print(f"{'digit':>6s} {'label':>7s} {'photos':>7s} {'cv right':>9s} {'fit right':>10s}")
    for d in sorted(asl_photos.DIGITS, reverse=True):
        m = digits == d
        print(f"{d:6d} {asl_photos.EXPECTED[d]:>7s} {m.sum():7d} {right[m].mean():9.3f} "
              f"{full[m].mean():10.3f}")  # fmt: skip
    block = {k: getattr(th, k) for k in ("shape_bias", *(f"w_{n}" for n in SHAPE_FEATURES))}
    print("\n".join(f"    {k}: {v}" for k, v in block.items()))
    if args.write:
        text = CONFIG.read_text()
        for k, v in block.items():
            text, n = re.subn(rf"(\n    {k}: )[-0-9.e]+", rf"\g<1>{v}", text)
            if n != 1:
                raise SystemExit(f"{CONFIG}: no single '{k}:' line to write")
        CONFIG.write_text(text)
        print(f"wrote {CONFIG}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
