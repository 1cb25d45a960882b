"""Tabulate the robot's own pinches for the retargeter's pinch postures (retarget/postures.py).

    .venv/bin/python scripts/fit_pinch_postures.py [--write]

Per pinch finger (index, middle, ring): the scripted expert's pinch
(:func:`dexhand.envs.object_experts.pinch_object_poses`) of a ``CUBE_M`` cube, its faces across
the finger's pinch line (``PINCH_AXES``), centred at the finger's pinch_object place plus each
offset of a grid (``STEP_MM`` apart, ``HALF`` steps each way on each axis: the places' boxes
are 8 mm). Each grid point's solve starts from its solved neighbour nearest the centre (the
centre's from the pinch task's pose), so neighbouring postures are one branch of the problem
and interpolate. A point with no closed pinch (out of the hand's reach: the index's toward the
palm, the middle's deeper into it, the ring's toward the thumb side) takes the nearest solved
point's pose and is listed under ``filled``. ``--write`` writes the table to
``configs/retarget/pinch_postures.json``; without it, the script prints what it would write.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

from dexhand.envs.object_experts import pinch_object_poses
from dexhand.robots.model.hand_config import load_hand_config
from dexhand.robots.model.kinematics import ChainKinematics, LeanChain
from dexhand.robots.sim.objects import (
    PINCH_AXES,
    PINCH_DENSITY,
    PINCH_PLACES,
    SceneObject,
    _quat_x_to,
)
from dexhand.teleop.retarget.posture_table import DEFAULT_TABLE, hand_signature, table_path

# A closed pinch: the pads squeeze a cube this small (a held cube stops them). Closing on the
# table's posture at the cube's offset held 39 of 40 pinch_object cubes; with 2 mm, 33; 1 mm, 28.
CUBE_M = 0.004
STEP_MM = 5.0
HALF = 2  # grid points each way from the centre, per axis


def _cube(finger: str, offset_mm: np.ndarray) -> SceneObject:
    quat = tuple(float(v) for v in _quat_x_to(np.asarray(PINCH_AXES[finger])))
    centre = tuple(float(v) for v in np.asarray(PINCH_PLACES[finger]) + offset_mm / 1000.0)
    return SceneObject("cube", (CUBE_M,) * 3, centre, quat, True, finger, PINCH_DENSITY)


def finger_table(hand, finger: str) -> dict:
    """{"poses_deg": [i][j][k] -> 8 angles (finger, then thumb), "filled": [[i, j, k], ...]}."""
    names = [c.name for c in hand.chains]
    fi, ti = names.index(finger), names.index("thumb")
    grid = itertools.product(range(-HALF, HALF + 1), repeat=3)
    keys = sorted(grid, key=lambda k: sum(map(abs, k)))
    solved: dict[tuple, np.ndarray] = {}
    for key in keys:
        near = None
        if solved:
            nb = min(solved, key=lambda k: sum(abs(a - b) for a, b in zip(k, key, strict=True)))
            near = np.zeros(len(hand.joint_names))
            near[4 * fi : 4 * fi + 4], near[4 * ti : 4 * ti + 4] = solved[nb][:4], solved[nb][4:]
        cube = _cube(finger, STEP_MM * np.asarray(key, float))
        q = next(pinch_object_poses(hand, cube, finger, near_deg=near), None)
        if q is not None:
            solved[key] = np.r_[q[4 * fi : 4 * fi + 4], q[4 * ti : 4 * ti + 4]]
    if (0, 0, 0) not in solved:
        raise RuntimeError(f"no closed {finger} pinch at its place")
    n = 2 * HALF + 1
    poses = [[[None] * n for _ in range(n)] for _ in range(n)]
    filled = []
    for key in itertools.product(range(-HALF, HALF + 1), repeat=3):
        src = key
        if key not in solved:
            src = min(solved, key=lambda k: sum((a - b) ** 2 for a, b in zip(k, key, strict=True)))
            filled.append([k + HALF for k in key])
        i, j, k = (v + HALF for v in key)
        poses[i][j][k] = [round(float(v), 3) for v in solved[src]]
    return {"poses_deg": poses, "filled": filled}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help=f"write {DEFAULT_TABLE}")
    args = ap.parse_args()
    hand = load_hand_config()
    table = {
        "about": "the robot's closed pinches per finger over a grid of offsets from its "
        "pinch_object place (scripts/fit_pinch_postures.py)",
        "cube_mm": CUBE_M * 1000.0,
        "step_mm": STEP_MM,
        "half": HALF,
        "hand_tips_mm": hand_signature(
            {c.name: LeanChain(ChainKinematics(c), 1000.0) for c in hand.chains}
        ),
        "fingers": {},
    }
    for finger in PINCH_PLACES:
        start = time.perf_counter()
        table["fingers"][finger] = finger_table(hand, finger)
        filled = len(table["fingers"][finger]["filled"])
        print(f"{finger}: {filled} of {(2 * HALF + 1) ** 3} points filled from a neighbour, "
              f"{time.perf_counter() - start:.0f} s", file=sys.stderr)  # fmt: skip
    text = json.dumps(table, indent=None, separators=(",", ":")) + "\n"
    if args.write:
        Path(table_path(DEFAULT_TABLE)).write_text(text)
        print(f"wrote {table_path(DEFAULT_TABLE)}", file=sys.stderr)
    else:
        print(text)


if __name__ == "__main__":
    main()
