"""Load ``configs/hand/*.yaml`` into typed, validated objects.

The YAML file is the single source of truth for the hand. Every error names the file and the
field (as a dotted path) so that a broken description is fixed in one look.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

CHAIN_TYPES = ("finger", "thumb")
N_ACTUATED = 4  # q2..q5 of every chain


class HandConfigError(ValueError):
    """A hand description that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class DHRow:
    """One standard DH row: ``Rz(theta + offset) Tz(d) Tx(a) Rx(alpha)``; metres, radians."""

    d: float
    a: float
    alpha: float
    offset: float


@dataclass(frozen=True)
class ChainSpec:
    """One kinematic chain (a finger or the thumb) mounted on the palm."""

    name: str
    type: str  # "finger" | "thumb"
    joint_names: tuple[str, ...]  # q2..q5
    servo_ids: tuple[int, ...]
    base: np.ndarray  # (4, 4) palm <- DH base frame, metres
    dh: tuple[DHRow, ...]  # 5 rows; row 0 is the fixed base offset
    signs: np.ndarray  # (4,) theta_i = offset_i + sign_i * q_i
    lower: np.ndarray  # (4,) radians
    upper: np.ndarray  # (4,) radians

    @property
    def link_sum_mm(self) -> float:
        """The paper's structural length L = sum(|a_i| + |d_i|) in mm."""
        return 1000.0 * sum(abs(r.a) + abs(r.d) for r in self.dh)

    @property
    def signed_link_sum_mm(self) -> float:
        """sum(a_i + d_i) with d_i signed (the thumb's d_2 is negative)."""
        return 1000.0 * sum(r.a + r.d for r in self.dh)

    def with_limits(self, lower: np.ndarray, upper: np.ndarray, name: str) -> ChainSpec:
        """The same chain with other joint limits (used for the C-Hand comparison finger)."""
        return ChainSpec(
            name,
            self.type,
            self.joint_names,
            self.servo_ids,
            self.base,
            self.dh,
            self.signs,
            np.asarray(lower, float),
            np.asarray(upper, float),
        )


@dataclass(frozen=True)
class ServoSpec:
    model: str
    protocol: int


@dataclass(frozen=True)
class DynamicsSpec:
    """Servo and joint dynamics (SI units), the one source for the simulation and the exports.

    Every joint is driven by a position servo, ``torque = kp (target - q)`` clipped to
    ``+-force_limit``, and adds ``damping * qdot`` and the rotor's ``armature``. The
    ``velocity_limit`` is the URDF's ``<limit velocity>``; the MuJoCo model does not clip speed.
    """

    kp: float  # N m / rad
    damping: float  # N m s / rad
    armature: float  # kg m^2
    force_limit: float  # N m
    velocity_limit: float  # rad / s


# Field -> (smallest allowed value, whether the bound itself is allowed).
_DYNAMICS_BOUNDS = {
    "kp": (0.0, False),
    "damping": (0.0, True),
    "armature": (0.0, True),
    "force_limit": (0.0, False),
    "velocity_limit": (0.0, False),
}


@dataclass(frozen=True)
class HandConfig:
    """The whole hand: chains in servo-ID order, the comparison finger and the servo models."""

    name: str
    source: str
    convention: str
    chains: tuple[ChainSpec, ...]
    c_hand_finger: ChainSpec
    servos: dict[str, ServoSpec]
    dynamics: DynamicsSpec

    @property
    def joint_names(self) -> list[str]:
        """All 16 joint names in servo-ID order (the order used everywhere)."""
        return [n for c in self.chains for n in c.joint_names]

    @property
    def servo_ids(self) -> list[int]:
        return [i for c in self.chains for i in c.servo_ids]

    @property
    def lower(self) -> np.ndarray:
        return np.concatenate([c.lower for c in self.chains])

    @property
    def upper(self) -> np.ndarray:
        return np.concatenate([c.upper for c in self.chains])

    def chain(self, name: str) -> ChainSpec:
        for c in self.chains:
            if c.name == name:
                return c
        raise KeyError(f"no chain named {name!r}; chains are {[c.name for c in self.chains]}")

    def representative(self, chain_type: str) -> ChainSpec:
        """The first chain of a type (the three fingers are identical)."""
        return next(c for c in self.chains if c.type == chain_type)


def default_config_path() -> Path:
    return Path(str(resources.files("dexhand.configs") / "hand" / "dexhand.yaml"))


class _Reader:
    """Field access with errors that name the file and the dotted path of the field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, path: str, problem: str) -> HandConfigError:
        return HandConfigError(f"{self.source}: field '{path}': {problem}")

    def get(self, node: Any, key: str, path: str) -> Any:
        if not isinstance(node, dict):
            raise self.fail(path, f"expected a mapping, got {type(node).__name__}")
        if key not in node:
            raise self.fail(f"{path}.{key}" if path else key, "missing")
        return node[key]

    def number(self, node: Any, key: str, path: str) -> float:
        value = self.get(node, key, path)
        full = f"{path}.{key}" if path else key
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(full, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise self.fail(full, f"must be finite, got {value!r}")
        return float(value)

    def vector(self, node: Any, key: str, path: str, length: int) -> np.ndarray:
        value = self.get(node, key, path)
        full = f"{path}.{key}" if path else key
        if not isinstance(value, list) or len(value) != length:
            raise self.fail(full, f"expected a list of {length} numbers, got {value!r}")
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            raise self.fail(full, f"expected numbers, got {value!r}")
        return np.asarray(value, dtype=float)

    def limits(self, node: Any, key: str, path: str) -> tuple[np.ndarray, np.ndarray]:
        value = self.get(node, key, path)
        full = f"{path}.{key}" if path else key
        if not isinstance(value, list) or len(value) != N_ACTUATED:
            raise self.fail(full, f"expected {N_ACTUATED} [lower, upper] pairs, got {value!r}")
        lower, upper = [], []
        for i, pair in enumerate(value):
            ok = isinstance(pair, list) and len(pair) == 2
            if not ok or not all(isinstance(v, int | float) for v in pair):
                raise self.fail(f"{full}[{i}]", f"expected [lower, upper], got {pair!r}")
            if pair[0] > pair[1]:
                raise self.fail(f"{full}[{i}]", f"lower {pair[0]} is above upper {pair[1]}")
            lower.append(pair[0])
            upper.append(pair[1])
        return np.radians(lower), np.radians(upper)


def _base_transform(r: _Reader, node: Any, path: str) -> np.ndarray:
    origin = r.vector(node, "origin", path, 3) / 1000.0
    axes = np.stack([r.vector(node, k, path, 3) for k in ("x", "y", "z")], axis=1)
    if not np.allclose(axes.T @ axes, np.eye(3), atol=1e-9) or np.linalg.det(axes) < 0:
        raise r.fail(path, "axes x, y, z must be orthonormal and right-handed")
    base = np.eye(4)
    base[:3, :3] = axes
    base[:3, 3] = origin
    return base


def _dh_rows(r: _Reader, tables: Any, chain_type: str) -> tuple[DHRow, ...]:
    path = f"dh_tables.{chain_type}"
    rows = r.get(tables, chain_type, "dh_tables")
    if not isinstance(rows, list) or len(rows) != N_ACTUATED + 1:
        raise r.fail(path, f"expected {N_ACTUATED + 1} rows, got {rows!r}")
    out = []
    for i, row in enumerate(rows):
        p = f"{path}[{i}]"
        out.append(
            DHRow(
                d=r.number(row, "d", p) / 1000.0,
                a=r.number(row, "a", p) / 1000.0,
                alpha=math.radians(r.number(row, "alpha", p)),
                offset=math.radians(r.number(row, "offset", p)),
            )
        )
    return tuple(out)


def _dynamics(r: _Reader, node: Any) -> DynamicsSpec:
    if not isinstance(node, dict):
        raise r.fail("dynamics", f"expected a mapping, got {node!r}")
    unknown = sorted(set(node) - set(_DYNAMICS_BOUNDS))
    if unknown:
        raise r.fail(
            f"dynamics.{unknown[0]}", f"unknown field; fields are {list(_DYNAMICS_BOUNDS)}"
        )
    values = {}
    for key, (low, inclusive) in _DYNAMICS_BOUNDS.items():
        value = r.number(node, key, "dynamics")
        if value < low or (value == low and not inclusive):
            relation = ">=" if inclusive else ">"
            raise r.fail(f"dynamics.{key}", f"must be {relation} {low:g}, got {value!r}")
        values[key] = value
    return DynamicsSpec(**values)


def parse_hand_config(data: Any, source: str, convention: str | None = None) -> HandConfig:
    """Build a :class:`HandConfig` from parsed YAML; ``convention`` overrides the file's."""
    r = _Reader(source)
    if not isinstance(data, dict):
        raise HandConfigError(f"{source}: expected a mapping at the top level")
    convention = convention or r.get(data, "convention", "")
    conventions = r.get(data, "conventions", "")
    if convention not in conventions:
        raise r.fail("convention", f"{convention!r} is not one of {sorted(conventions)}")
    tables = r.get(data, "dh_tables", "")
    limits = r.get(data, "limits", "")
    names = r.get(data, "joint_names", "")
    dh = {t: _dh_rows(r, tables, t) for t in CHAIN_TYPES}
    signs = {
        t: r.vector(conventions[convention], t, f"conventions.{convention}", N_ACTUATED)
        for t in CHAIN_TYPES
    }
    for t, s in signs.items():
        if not np.all(np.abs(s) == 1):
            raise r.fail(f"conventions.{convention}.{t}", f"signs must be +1 or -1, got {s}")
    bounds = {t: r.limits(limits, t, "limits") for t in CHAIN_TYPES}

    chains_node = r.get(data, "chains", "")
    if not isinstance(chains_node, list) or not chains_node:
        raise r.fail("chains", "expected a non-empty list")
    chains: list[ChainSpec] = []
    for i, node in enumerate(chains_node):
        p = f"chains[{i}]"
        name = r.get(node, "name", p)
        ctype = r.get(node, "type", p)
        if ctype not in CHAIN_TYPES:
            raise r.fail(f"{p}.type", f"{ctype!r} is not one of {CHAIN_TYPES}")
        templates = r.get(names, ctype, "joint_names")
        if not isinstance(templates, list) or len(templates) != N_ACTUATED:
            raise r.fail(f"joint_names.{ctype}", f"expected {N_ACTUATED} names")
        ids = r.get(node, "servo_ids", p)
        if (
            not isinstance(ids, list)
            or len(ids) != N_ACTUATED
            or not all(
                isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= 252 for x in ids
            )
        ):
            raise r.fail(f"{p}.servo_ids", f"expected {N_ACTUATED} servo IDs in 0..252")
        chains.append(
            ChainSpec(
                name=name,
                type=ctype,
                joint_names=tuple(t.format(f=name) for t in templates),
                servo_ids=tuple(ids),
                base=_base_transform(r, r.get(node, "base", p), f"{p}.base"),
                dh=dh[ctype],
                signs=signs[ctype],
                lower=bounds[ctype][0],
                upper=bounds[ctype][1],
            )
        )
    all_ids = [i for c in chains for i in c.servo_ids]
    if len(set(all_ids)) != len(all_ids):
        raise r.fail("chains", f"servo IDs must be unique, got {all_ids}")
    all_names = [n for c in chains for n in c.joint_names]
    if len(set(all_names)) != len(all_names):
        raise r.fail("chains", f"joint names must be unique, got {all_names}")

    ch = r.get(data, "c_hand_finger", "")
    ch_table = r.get(ch, "dh_table", "c_hand_finger")
    if ch_table not in CHAIN_TYPES:
        raise r.fail("c_hand_finger.dh_table", f"{ch_table!r} is not one of {CHAIN_TYPES}")
    ch_lower, ch_upper = r.limits(ch, "limits", "c_hand_finger")
    template = next(c for c in chains if c.type == ch_table)
    c_hand = template.with_limits(ch_lower, ch_upper, "c_hand_finger")

    servos_node = r.get(data, "servos", "")
    servos = {}
    for key, node in servos_node.items():
        model = r.get(node, "model", f"servos.{key}")
        protocol = r.get(node, "protocol", f"servos.{key}")
        servos[key] = ServoSpec(str(model), int(protocol))

    return HandConfig(
        name=str(r.get(data, "name", "")),
        source=source,
        convention=convention,
        chains=tuple(chains),
        c_hand_finger=c_hand,
        servos=servos,
        dynamics=_dynamics(r, r.get(data, "dynamics", "")),
    )


def load_hand_config(path: str | Path | None = None, convention: str | None = None) -> HandConfig:
    """Load and validate a hand description (the packaged default when ``path`` is None)."""
    path = Path(path) if path is not None else default_config_path()
    if not path.is_file():
        raise HandConfigError(f"{path}: hand description not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise HandConfigError(f"{path}: not valid YAML: {err}") from err
    return parse_hand_config(data, str(path), convention)
