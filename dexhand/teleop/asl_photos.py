"""Real people's hands for pinch recognition: the ASL digit photos, tracked and scored.

``../shared/data/asl_dev/<digit>/*.JPG`` (see its README) holds photos of real right hands
making the ASL digits 1-9. Digits 9, 8 and 7 are thumb pinches of the index, middle and ring
finger; the others must make no robot pinch (6: thumb on the little finger, which the robot
lacks; 3, 2, 1: the thumb resting on curled fingers; 5, 4: open hands).

- :func:`photo_set`: the photos and their digits, in a seeded shuffle (a handshape follows
  another person's handshape, as the README asks).
- :func:`tracked`: their MediaPipe keypoints (:func:`~dexhand.teleop.photos.track_photos`),
  cached under ``outputs/cache`` by a digest of the photo bytes, the tracker's version and
  the way photos are prepared, so a change of any of them re-tracks.
- :func:`robot_pinches`: the whole stream retargeted the way ``dexhand retarget --calibrate``
  does it (one retargeter, hand size from the whole stream, warm start from the previous
  frame, so from the previous person), and each photo's robot pinch on its last frame: the
  finger whose robot tip is within ``CLOSED_MM`` of the robot thumb tip when no other is
  ("none" if none is, "several" if more than one is).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dexhand.teleop import photos
from dexhand.teleop.pinch import PINCH_FINGERS

REPO = Path(__file__).resolve().parents[2]
ASL_DEV = REPO.parent / "shared" / "data" / "asl_dev"
CACHE = REPO / "outputs" / "cache"
DIGITS = tuple(range(1, 10))
EXPECTED = {9: "index", 8: "middle", 7: "ring"} | {d: "none" for d in (1, 2, 3, 4, 5, 6)}
CLOSED_MM = 20.0
COLUMNS = ("index", "middle", "ring", "none", "several")


def photo_set(
    root: Path = ASL_DEV, per_digit: int | None = None, seed: int = 0
) -> tuple[list[Path], np.ndarray]:
    """Photo paths and their digits, shuffled with ``seed``; ``per_digit`` takes that many
    photos of each digit (evenly spaced in name order: a fixed subset for tests)."""
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no ASL photo folder (see ../shared/data/README.md)")
    paths: list[Path] = []
    digits: list[int] = []
    for d in DIGITS:
        files = sorted(p for p in (root / str(d)).glob("*") if p.suffix.lower() in (".jpg", ".png"))
        if not files:
            raise FileNotFoundError(f"{root / str(d)}: no photos")
        if per_digit is not None:
            files = [
                files[i] for i in np.linspace(0, len(files) - 1, per_digit).round().astype(int)
            ]
        paths += files
        digits += [d] * len(files)
    order = np.random.default_rng(seed).permutation(len(paths))
    return [paths[i] for i in order], np.array(digits)[order]


def _digest(paths: Sequence[Path], hold: int) -> str:
    import mediapipe

    h = hashlib.sha256()
    recipe = {"mediapipe": mediapipe.__version__, "pad": photos.PAD, "size": photos.SIZE,
              "hold": hold, "model_complexity": 1}  # fmt: skip
    h.update(json.dumps(recipe, sort_keys=True).encode())
    for p in paths:
        h.update(p.name.encode())
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()[:16]


def tracked(
    paths: Sequence[Path], hold: int = photos.HOLD, cache: Path | None = CACHE
) -> np.ndarray:
    """Keypoints (len(paths), hold, 21, 3) m of the photos tracked in this order; read from
    (and written to) ``cache`` when given."""
    paths = [Path(p) for p in paths]
    file = None
    if cache is not None:
        file = cache / f"asl_keypoints_{_digest(paths, hold)}.npy"
        if file.is_file():
            return np.load(file)
    kp = photos.track_photos(paths, hold=hold)
    if file is not None:
        file.parent.mkdir(parents=True, exist_ok=True)
        tmp = file.with_suffix(".tmp.npy")
        np.save(tmp, kp)
        tmp.replace(file)
    return kp


def robot_pinches(kp: np.ndarray, cfg=None, hand_config=None) -> list[str]:
    """Each photo's robot pinch (see the module docstring) for keypoints (N, hold, 21, 3)."""
    from dexhand.teleop.retarget.metrics import thumb_gaps_mm
    from dexhand.teleop.retarget.retargeter import Retargeter

    rt = Retargeter(cfg, hand_config)
    flat = kp.reshape(-1, 21, 3)
    rt.calibrate(flat)
    q = np.array([rt.retarget(k) for k in flat]).reshape(*kp.shape[:2], -1)[:, -1]
    gaps = thumb_gaps_mm(q, rt)
    closed = np.stack([gaps[f] < CLOSED_MM for f in PINCH_FINGERS], axis=-1)
    return [
        PINCH_FINGERS[int(np.argmax(c))]
        if c.sum() == 1
        else ("none" if c.sum() == 0 else "several")
        for c in closed
    ]


def confusion(pred: Sequence[str], digits: np.ndarray) -> dict[str, dict]:
    """Per digit: the expected pinch, photo count, share right and share of each outcome."""
    out = {}
    for d in sorted(set(digits.tolist()), reverse=True):
        p = [x for x, g in zip(pred, digits, strict=True) if g == d]
        shares = {c: round(sum(x == c for x in p) / len(p), 3) for c in COLUMNS}
        out[f"asl_{d}"] = {"label": EXPECTED[d], "photos": len(p), "right": shares[EXPECTED[d]],
                           **shares}  # fmt: skip
    return out
