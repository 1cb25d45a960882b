"""Fit the pinch shape model (teleop/pinch_model.py) on real tracked hands; print its CV.

    .venv/bin/python scripts/fit_pinch_model.py [--write]

Data: the ASL development photos (``../shared/data/asl_dev``, tracked and cached by
:mod:`dexhand.teleop.asl_photos`), the last ``FRAMES`` frames of each photo's hold, one row
per (frame, finger) that passes the distance and nearest gates; label 1 when the photo is
that finger's pinch (ASL 9, 8, 7). The synthetic handshapes (seeds 0-39, as drawn and as a
tracker reports them) add rows with a total weight of ``SYNTHETIC_WEIGHT`` of the real ones,
so that the pinches the photos lack (the other fingers tucked, tips a few mm apart) count.

Model: ``pinch_model.INPUTS`` standardised, one tanh layer of ``HIDDEN`` units, one logit;
weighted cross-entropy with an L2 penalty (``WEIGHT_DECAY``), full-batch Adam, seeded (torch
on one CPU thread: the same weights on every run). Cross-validation: ``FOLDS`` folds of
different photos (every frame of a photo in one fold); per digit, the share of photos whose
last frame has the right finger at activation >= 0.5 and no other (the classifier, before
the retargeter). ``--write`` writes the model fitted on all the rows to
``configs/retarget/pinch_shape_model.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from dexhand.teleop import asl_photos, pinch_model
from dexhand.teleop.pinch import (
    PINCH_FINGERS,
    PinchThresholds,
    contact_gates,
    hand_size,
    shape_features,
)
from dexhand.teleop.pinch_model import DEFAULT_MODEL, INPUTS, PRESETS, ShapeModel

FRAMES = 4  # the last frames of each photo's hold
FOLDS = 5
HIDDEN = 16
WEIGHT_DECAY = 0.1
EPOCHS = 400
SYNTHETIC_WEIGHT = 3.0
SYNTHETIC_SEEDS = range(40)  # the tests use seeds 100-111


def _rows(kp: np.ndarray, label: str | None, size: float, th: PinchThresholds):
    """(features, y) of the fingers of one frame that pass the distance and nearest gates."""
    for f in PINCH_FINGERS:
        g = contact_gates(kp, f, th, size)
        if g["distance"] > 0.0 and g["nearest"] > 0.0:
            feats = shape_features(kp, f, size)
            yield [feats[n] for n in INPUTS], float(label == f)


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


def fit(X: np.ndarray, y: np.ndarray, w_row: np.ndarray, seed: int = 0) -> ShapeModel:
    """The shape model fitted to rows ``X`` (n, inputs), labels ``y``, row weights ``w_row``."""
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    mean, scale = X.mean(0), X.std(0)
    scale = np.where(scale > 1e-9, scale, 1.0)  # an input constant in the data (none today)
    Z = torch.tensor((X - mean) / scale, dtype=torch.float32)
    target = torch.tensor(y, dtype=torch.float32)
    weight = torch.tensor(w_row / w_row.mean(), dtype=torch.float32)
    net = torch.nn.Sequential(torch.nn.Linear(X.shape[1], HIDDEN), torch.nn.Tanh(),
                              torch.nn.Linear(HIDDEN, 1))  # fmt: skip
    opt = torch.optim.Adam(net.parameters(), lr=1e-2, weight_decay=WEIGHT_DECAY)
    loss_fn = torch.nn.functional.binary_cross_entropy_with_logits
    for _ in range(EPOCHS):
        opt.zero_grad()
        loss_fn(net(Z)[:, 0], target, weight=weight).backward()
        opt.step()
    first, last = net[0], net[2]
    return ShapeModel(INPUTS, mean, scale, first.weight.detach().double().numpy(),
                      first.bias.detach().double().numpy(),
                      last.weight.detach().double().numpy()[0],
                      float(last.bias.detach()))  # fmt: skip


def with_model(model: ShapeModel, base: PinchThresholds) -> PinchThresholds:
    """``base`` scoring with ``model`` (kept in memory, no file written)."""
    return dataclasses.replace(base, shape_model=pinch_model.remember(model))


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
    ap.add_argument("--write", action="store_true", help="write the fitted model file")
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
        model = fit(X, y, np.r_[np.ones(train.sum()), ws])
        test = folds == k
        right[test] = photo_right(with_model(model, base), kp[test], digits[test], size)
    model = fit(np.r_[Xr, Xs], np.r_[yr, ys], np.r_[np.ones(len(yr)), ws])
    full = np.array(photo_right(with_model(model, base), kp, digits, size))
    print(f"{'digit':>6s} {'label':>7s} {'photos':>7s} {'cv right':>9s} {'fit right':>10s}")
    for d in sorted(asl_photos.DIGITS, reverse=True):
        m = digits == d
        print(f"{d:6d} {asl_photos.EXPECTED[d]:>7s} {m.sum():7d} {right[m].mean():9.3f} "
              f"{full[m].mean():10.3f}")  # fmt: skip
    if args.write:
        path = PRESETS / DEFAULT_MODEL
        note = (f"scripts/fit_pinch_model.py: {len(yr)} rows from {len(digits)} ASL photos, "
                f"{len(ys)} synthetic; hidden {HIDDEN}, weight decay {WEIGHT_DECAY}")  # fmt: skip
        model.save(path, note)
        print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
