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

from dexhand.robots.model.hand_fields import N_ACTUATED, FieldReader, HandConfigError

CHAIN_TYPES = ("finger", "thumb")
# The fields of each part of the file: anything else is a typo and an error.
TOP_FIELDS = (
    "name", "units", "convention", "conventions", "dh_tables", "limits", "c_hand_finger",
    "joint_names", "chains", "servos", "dynamics",
)  # fmt: skip
UNITS = {"length": "mm", "angle": "deg"}  # the only units the loader reads
DH_FIELDS = ("d", "a", "alpha", "offset")
CHAIN_FIELDS = ("name", "type", "servo_ids", "base")
BASE_FIELDS = ("origin", "x", "y", "z")
# The servo buses and their protocol numbers (dexhand.robots.bus.protocol.PROTOCOLS).
SERVO_PROTOCOLS = {"feetech-sts": 0, "feetech-scs": 1, "dynamixel": 2}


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


def _base_transform(r: FieldReader, node: Any, path: str) -> np.ndarray:
    r.only(node, path, BASE_FIELDS)
    origin = r.vector(node, "origin", path, 3) / 1000.0
    axes = np.stack([r.vector(node, k, path, 3) for k in ("x", "y", "z")], axis=1)
    if not np.allclose(axes.T @ axes, np.eye(3), atol=1e-9) or np.linalg.det(axes) < 0:
        raise r.fail(path, "axes x, y, z must be orthonormal and right-handed")
    base = np.eye(4)
    base[:3, :3] = axes
    base[:3, 3] = origin
    return base


def _dh_rows(r: FieldReader, tables: Any, chain_type: str) -> tuple[DHRow, ...]:
    path = f"dh_tables.{chain_type}"
    rows = r.get(tables, chain_type, "dh_tables")
    if not isinstance(rows, list) or len(rows) != N_ACTUATED + 1:
        raise r.fail(path, f"expected {N_ACTUATED + 1} rows, got {rows!r}")
    out = []
    for i, row in enumerate(rows):
        p = f"{path}[{i}]"
        r.only(row, p, DH_FIELDS)
        out.append(
            DHRow(
                d=r.number(row, "d", p) / 1000.0,
                a=r.number(row, "a", p) / 1000.0,
                alpha=math.radians(r.number(row, "alpha", p)),
                offset=math.radians(r.number(row, "offset", p)),
            )
        )
    return tuple(out)


def _units(r: FieldReader, data: dict) -> None:
    """``units``, if given, must be the ones the loader reads (mm and degrees)."""
    if "units" not in data:
        return
    r.only(data["units"], "units", tuple(UNITS))
    for key, unit in data["units"].items():
        if unit != UNITS[key]:
            raise r.fail(f"units.{key}", f"only {UNITS[key]!r} is supported, got {unit!r}")


def _joint_names(r: FieldReader, names: Any, ctype: str, chain: str) -> tuple[str, ...]:
    """The chain's joint names from the ``joint_names`` templates (``{f}``: the chain name)."""
    path = f"joint_names.{ctype}"
    templates = r.get(names, ctype, "joint_names")
    if not isinstance(templates, list) or len(templates) != N_ACTUATED:
        raise r.fail(path, f"expected {N_ACTUATED} names, got {templates!r}")
    out = []
    for i, t in enumerate(templates):
        try:
            out.append(t.format(f=chain))
        except (AttributeError, KeyError, IndexError, ValueError) as err:
            raise r.fail(f"{path}[{i}]", f"a name or a '{{f}}' template, got {t!r}") from err
    return tuple(out)


def _servos(r: FieldReader, node: Any) -> dict[str, ServoSpec]:
    """``servos``: per bus (``SERVO_PROTOCOLS``), the servo model and its protocol number."""
    r.only(node, "servos", tuple(SERVO_PROTOCOLS))
    out = {}
    for key, spec in node.items():
        p = f"servos.{key}"
        r.only(spec, p, ("model", "protocol"))
        model = r.get(spec, "model", p)
        protocol = r.get(spec, "protocol", p)
        if not isinstance(model, str) or not model:
            raise r.fail(f"{p}.model", f"expected a servo model name, got {model!r}")
        if protocol != SERVO_PROTOCOLS[key] or isinstance(protocol, bool):
            raise r.fail(
                f"{p}.protocol",
                f"the {key} bus is protocol {SERVO_PROTOCOLS[key]}, got {protocol!r}",
            )
        out[key] = ServoSpec(model, int(protocol))
    return out


def _dynamics(r: FieldReader, node: Any) -> DynamicsSpec:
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
    r = FieldReader(source)
    if not isinstance(data, dict):
        raise HandConfigError(f"{source}: expected a mapping at the top level")
    r.only(data, "", TOP_FIELDS)
    _units(r, data)
    convention = convention or r.get(data, "convention", "")
    conventions = r.get(data, "conventions", "")
    r.only(conventions, "conventions", list(conventions) if isinstance(conventions, dict) else [])
    if not isinstance(convention, str) or convention not in conventions:
        raise r.fail("convention", f"{convention!r} is not one of {sorted(conventions)}")
    for name, table in conventions.items():
        r.only(table, f"conventions.{name}", CHAIN_TYPES)
    tables = r.get(data, "dh_tables", "")
    limits = r.get(data, "limits", "")
    names = r.get(data, "joint_names", "")
    for key, node in (("dh_tables", tables), ("limits", limits), ("joint_names", names)):
        r.only(node, key, CHAIN_TYPES)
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
        r.only(node, p, CHAIN_FIELDS)
        name = r.get(node, "name", p)
        if not isinstance(name, str) or not name.isidentifier():
            raise r.fail(f"{p}.name", f"expected a name like 'index', got {name!r}")
        ctype = r.get(node, "type", p)
        if ctype not in CHAIN_TYPES:
            raise r.fail(f"{p}.type", f"{ctype!r} is not one of {CHAIN_TYPES}")
        joint_names = _joint_names(r, names, ctype, name)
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
                joint_names=joint_names,
                servo_ids=tuple(ids),
                base=_base_transform(r, r.get(node, "base", p), f"{p}.base"),
                dh=dh[ctype],
                signs=signs[ctype],
                lower=bounds[ctype][0],
                upper=bounds[ctype][1],
            )
        )
    absent = [t for t in CHAIN_TYPES if not any(c.type == t for c in chains)]
    if absent:
        raise r.fail(
            "chains",
            f"no chain of type {absent[0]!r}: the hand needs at least one of each of "
            f"{CHAIN_TYPES} (got {[c.name for c in chains]})",
        )
    all_ids = [i for c in chains for i in c.servo_ids]
    if len(set(all_ids)) != len(all_ids):
        raise r.fail("chains", f"servo IDs must be unique, got {all_ids}")
    all_names = [n for c in chains for n in c.joint_names]
    if len(set(all_names)) != len(all_names):
        raise r.fail("chains", f"joint names must be unique, got {all_names}")

    ch = r.get(data, "c_hand_finger", "")
    r.only(ch, "c_hand_finger", ("dh_table", "limits"))
    ch_table = r.get(ch, "dh_table", "c_hand_finger")
    if ch_table not in CHAIN_TYPES:
        raise r.fail("c_hand_finger.dh_table", f"{ch_table!r} is not one of {CHAIN_TYPES}")
    ch_lower, ch_upper = r.limits(ch, "limits", "c_hand_finger")
    template = next(c for c in chains if c.type == ch_table)
    c_hand = template.with_limits(ch_lower, ch_upper, "c_hand_finger")

    servos = _servos(r, r.get(data, "servos", ""))
    hand_name = r.get(data, "name", "")
    if not isinstance(hand_name, str) or not hand_name:
        raise r.fail("name", f"expected a non-empty name, got {hand_name!r}")

    return HandConfig(
        name=hand_name,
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
