"""The design space: palm-layout (and optional link-length) variables <-> a hand YAML.

A design is the packaged default hand description with some numbers changed; everything that
is not a design variable (joint names and order, servo IDs, limits, sign convention, servos,
dynamics) is copied unchanged, so a written design is accepted wherever a hand config is.

Variables (bounds in :data:`PALM_VARIABLES` and :data:`LINK_VARIABLES`, the default's value
in brackets):

* thumb base origin ``thumb_x, thumb_y, thumb_z`` (mm, palm frame) [25, 15, 30];
* thumb base orientation ``thumb_rx, thumb_ry, thumb_rz`` (deg): the default's base axes turned
  about the palm's x, then y, then z axis (extrinsic) [0, 0, 0];
* ``finger_spacing`` (mm): index at +s and ring at -s in palm y, middle at 0 [45];
* ``finger_splay`` (deg): index base turned toward the thumb side, ring base away from it, by
  this angle about the palm normal x, so the fingers fan out when positive [0];
* ``finger_drop`` (mm): index and ring bases this much lower (palm z) than the middle's [0];
* with link lengths: the main link lengths of the finger and thumb DH tables (mm, within
  15 % of the default's; all three fingers share one table);
* with joint zeros: ``thumb_rot_zero`` and ``thumb_ip_zero`` (deg, within +-30) [0, 0], added
  to the DH offset of the thumb's cmc_rot and ip rows: the servo keeps its range (the limits
  do not change) while the link it turns is mounted at another angle, so a human thumb that
  hyperextends in a pinch no longer drives the robot's joint onto its limit.

Designs are rounded (palm layout to 0.1 mm and 0.1 deg, link lengths to 0.01 mm, the
default's own precision) before use, so the file written is exactly the design evaluated.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from dexhand.robots.model.hand_config import (
    HandConfig,
    default_config_path,
    load_hand_config,
    parse_hand_config,
)


@dataclass(frozen=True)
class Variable:
    """One design variable: name, bounds and what it means (mm or deg)."""

    name: str
    lower: float
    upper: float
    unit: str
    doc: str
    decimals: int = 1  # the design is rounded to this many decimals


PALM_VARIABLES: tuple[Variable, ...] = (
    Variable("thumb_x", 18.0, 45.0, "mm", "thumb base origin, palm normal (out of the palm)"),
    Variable("thumb_y", -5.0, 45.0, "mm", "thumb base origin, toward the thumb side"),
    Variable("thumb_z", 5.0, 70.0, "mm", "thumb base origin, wrist -> fingers"),
    Variable("thumb_rx", -45.0, 45.0, "deg", "thumb base turned about the palm x axis"),
    Variable("thumb_ry", -45.0, 45.0, "deg", "thumb base turned about the palm y axis"),
    Variable("thumb_rz", -45.0, 45.0, "deg", "thumb base turned about the palm z axis"),
    Variable("finger_spacing", 26.0, 55.0, "mm", "index/ring base offset from the middle's"),
    Variable("finger_splay", -5.0, 20.0, "deg", "index and ring bases fanned out"),
    Variable("finger_drop", -5.0, 20.0, "mm", "index and ring bases below the middle's"),
)

# (table, row, field) of the link-length variables; bounds: +-15 % of the default's value.
LINK_FIELDS: tuple[tuple[str, int, str], ...] = (
    ("finger", 1, "a"),
    ("finger", 3, "a"),
    ("finger", 4, "a"),
    ("thumb", 2, "d"),
    ("thumb", 3, "a"),
    ("thumb", 4, "a"),
)
LINK_RANGE = 0.15
# Joint-zero variables: name -> (table, row) whose DH offset they shift; bounds in degrees.
ZERO_FIELDS: dict[str, tuple[str, int]] = {
    "thumb_rot_zero": ("thumb", 2),
    "thumb_ip_zero": ("thumb", 4),
}
ZERO_RANGE_DEG = 30.0
ZERO_VARIABLES: tuple[Variable, ...] = tuple(
    Variable(
        name, -ZERO_RANGE_DEG, ZERO_RANGE_DEG, "deg", f"DH {table} row {row + 1} offset change"
    )
    for name, (table, row) in ZERO_FIELDS.items()
)
FINGERS = ("index", "middle", "ring")


def default_raw() -> dict[str, Any]:
    """The packaged default hand description as parsed YAML (a fresh copy)."""
    return yaml.safe_load(default_config_path().read_text())


def link_variables(raw: dict[str, Any] | None = None) -> tuple[Variable, ...]:
    """The link-length variables, bounded to +-15 % of the default's lengths."""
    raw = raw if raw is not None else default_raw()
    out = []
    for table, row, key in LINK_FIELDS:
        value = float(raw["dh_tables"][table][row][key])
        lo, hi = sorted((value * (1 - LINK_RANGE), value * (1 + LINK_RANGE)))
        name = f"{table}_row{row + 1}_{key}"
        doc = f"DH {table} row {row + 1} {key}"
        out.append(Variable(name, round(lo, 2), round(hi, 2), "mm", doc, decimals=2))
    return tuple(out)


class DesignSpace:
    """Maps a vector of design variables to a hand description (raw YAML and HandConfig)."""

    def __init__(
        self,
        link_lengths: bool = False,
        base: dict[str, Any] | None = None,
        joint_zeros: bool = False,
    ):
        self.base = base if base is not None else default_raw()
        self.variables = (
            PALM_VARIABLES
            + (link_variables(self.base) if link_lengths else ())
            + (ZERO_VARIABLES if joint_zeros else ())
        )
        self.names = [v.name for v in self.variables]
        self.lower = np.array([v.lower for v in self.variables])
        self.upper = np.array([v.upper for v in self.variables])
        self._decimals = [v.decimals for v in self.variables]
        self._thumb_axes = np.column_stack(
            [np.asarray(self._chain("thumb")["base"][k], float) for k in ("x", "y", "z")]
        )

    def _chain(self, name: str, raw: dict[str, Any] | None = None) -> dict[str, Any]:
        raw = raw if raw is not None else self.base
        return next(c for c in raw["chains"] if c["name"] == name)

    def default_vector(self) -> np.ndarray:
        """The packaged default as a design vector (what the optimiser starts from)."""
        thumb = np.asarray(self._chain("thumb")["base"]["origin"], float)
        index = np.asarray(self._chain("index")["base"]["origin"], float)
        middle = np.asarray(self._chain("middle")["base"]["origin"], float)
        values = {
            "thumb_x": thumb[0],
            "thumb_y": thumb[1],
            "thumb_z": thumb[2],
            "thumb_rx": 0.0,
            "thumb_ry": 0.0,
            "thumb_rz": 0.0,
            "finger_spacing": index[1] - middle[1],
            "finger_splay": 0.0,
            "finger_drop": middle[2] - index[2],
        }
        for table, row, key in LINK_FIELDS:
            values[f"{table}_row{row + 1}_{key}"] = float(self.base["dh_tables"][table][row][key])
        values.update(dict.fromkeys(ZERO_FIELDS, 0.0))
        return np.array([values[n] for n in self.names])

    def vector_of(self, hand: HandConfig) -> np.ndarray:
        """Design ``hand`` (one this space writes) as a vector of this space, within bounds."""
        values = read_variables(hand)
        return self.clip_round(np.array([values[n] for n in self.names]))

    def clip_round(self, x: np.ndarray) -> np.ndarray:
        """``x`` rounded to each variable's decimals and kept inside the bounds."""
        x = np.clip(np.asarray(x, float), self.lower, self.upper)
        return np.array([round(float(v), d) for v, d in zip(x, self._decimals, strict=True)])

    def check(self, x: np.ndarray) -> np.ndarray:
        """``x`` as a float vector of the right size, or a ValueError naming the problem."""
        x = np.asarray(x, float)
        if x.shape != (len(self.names),) or not np.all(np.isfinite(x)):
            raise ValueError(f"expected {len(self.names)} finite design values, got {x!r}")
        return x

    def raw(self, x: np.ndarray) -> dict[str, Any]:
        """The hand description (parsed-YAML form) of design ``x`` (rounded, clipped)."""
        v = dict(zip(self.names, self.clip_round(self.check(x)).tolist(), strict=True))
        data = copy.deepcopy(self.base)
        thumb = self._chain("thumb", data)["base"]
        rot = Rotation.from_euler("xyz", [v["thumb_rx"], v["thumb_ry"], v["thumb_rz"]], True)
        axes = rot.as_matrix() @ self._thumb_axes
        thumb["origin"] = [v["thumb_x"], v["thumb_y"], v["thumb_z"]]
        for i, key in enumerate(("x", "y", "z")):
            thumb[key] = [_clean(c) for c in axes[:, i]]
        middle_z = float(self._chain("middle", data)["base"]["origin"][2])
        for name, side in zip(FINGERS, (1.0, 0.0, -1.0), strict=True):
            base = self._chain(name, data)["base"]
            # Turning about palm x by -side*splay tilts the index's z toward +y (the thumb).
            turn = Rotation.from_euler("x", -side * v["finger_splay"], True).as_matrix()
            base["origin"] = [
                0.0,
                _clean(side * v["finger_spacing"]),
                _clean(middle_z - abs(side) * v["finger_drop"]),
            ]
            for i, key in enumerate(("x", "y", "z")):
                base[key] = [_clean(c) for c in turn[:, i]]
        for table, row, key in LINK_FIELDS:
            name = f"{table}_row{row + 1}_{key}"
            if name in v:
                data["dh_tables"][table][row][key] = v[name]
        for name, (table, row) in ZERO_FIELDS.items():
            if name in v:
                dh = data["dh_tables"][table][row]
                dh["offset"] = round(float(dh["offset"]) + v[name], 1) + 0.0
        return data

    def config(self, x: np.ndarray, source: str = "design") -> HandConfig:
        """The validated :class:`HandConfig` of design ``x``."""
        return parse_hand_config(self.raw(x), source)

    def describe(self, x: np.ndarray) -> dict[str, float]:
        """``{variable: value}`` of design ``x`` (rounded, clipped)."""
        return dict(zip(self.names, self.clip_round(self.check(x)).tolist(), strict=True))


def _clean(value: float) -> float:
    """A float without numpy's type and without -0.0 (readable YAML)."""
    return float(value) + 0.0


def write_design(raw: dict[str, Any], path: str | Path, header: str = "") -> Path:
    """Write a hand description as YAML (``header`` lines become comments), validated first."""
    path = Path(path)
    parse_hand_config(raw, str(path))  # never write a file that does not load
    path.parent.mkdir(parents=True, exist_ok=True)
    comment = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    body = yaml.safe_dump(raw, sort_keys=False, default_flow_style=None, width=100)
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(comment + body)
    tmp.replace(path)
    return path


def read_variables(hand: HandConfig) -> dict[str, float]:
    """The design variables read back off any hand description (rounded as a design is).

    The inverse of :meth:`DesignSpace.raw` for the designs it writes; for other layouts the
    finger values are the index finger's (spacing: its y, splay: its tilt toward +y, drop:
    the middle's z minus its z).
    """
    space = DesignSpace(link_lengths=True, joint_zeros=True)
    reference = load_hand_config()
    thumb, index, middle = (hand.chain(n).base for n in ("thumb", "index", "middle"))
    turn = thumb[:3, :3] @ space._thumb_axes.T
    rx, ry, rz = Rotation.from_matrix(turn).as_euler("xyz", degrees=True)
    tilt = np.degrees(np.arctan2(index[1, 2], index[2, 2]))
    values = {
        "thumb_x": 1000 * thumb[0, 3],
        "thumb_y": 1000 * thumb[1, 3],
        "thumb_z": 1000 * thumb[2, 3],
        "thumb_rx": rx,
        "thumb_ry": ry,
        "thumb_rz": rz,
        "finger_spacing": 1000 * (index[1, 3] - middle[1, 3]),
        "finger_splay": tilt,
        "finger_drop": 1000 * (middle[2, 3] - index[2, 3]),
    }
    for table, row, key in LINK_FIELDS:
        dh = hand.representative(table).dh[row]
        values[f"{table}_row{row + 1}_{key}"] = 1000 * getattr(dh, key)
    for name, (table, row) in ZERO_FIELDS.items():
        turn = hand.representative(table).dh[row].offset
        values[name] = np.degrees(turn - reference.representative(table).dh[row].offset)
    return {
        k: round(float(v), space._decimals[space.names.index(k)]) + 0.0 for k, v in values.items()
    }
