"""Field access of the hand description, with errors that name the file and the dotted field."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dexhand.errors import DexHandUserError

N_ACTUATED = 4  # q2..q5 of every chain


class HandConfigError(DexHandUserError, ValueError):
    """A hand description that cannot be used; the message names the file and the field."""


def is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class FieldReader:
    """Field access with errors that name the file and the dotted path of the field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, path: str, problem: str) -> HandConfigError:
        return HandConfigError(f"{self.source}: field '{path}': {problem}")

    def only(self, node: Any, path: str, allowed: tuple[str, ...] | list[str]) -> None:
        """Reject a mapping with keys outside ``allowed`` (a typo must not be ignored)."""
        if not isinstance(node, dict):
            raise self.fail(path or "(top level)", f"expected a mapping, got {node!r}")
        unknown = [k for k in node if k not in allowed]
        if unknown:
            field = f"{path}.{unknown[0]}" if path else str(unknown[0])
            raise self.fail(field, f"unknown field; fields here are {list(allowed)}")

    def get(self, node: Any, key: str, path: str) -> Any:
        if not isinstance(node, dict):
            raise self.fail(path, f"expected a mapping, got {type(node).__name__}")
        if key not in node:
            raise self.fail(f"{path}.{key}" if path else key, "missing")
        return node[key]

    def number(self, node: Any, key: str, path: str) -> float:
        value = self.get(node, key, path)
        full = f"{path}.{key}" if path else key
        if not is_number(value):
            raise self.fail(full, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise self.fail(full, f"must be finite, got {value!r}")
        return float(value)

    def vector(self, node: Any, key: str, path: str, length: int) -> np.ndarray:
        value = self.get(node, key, path)
        full = f"{path}.{key}" if path else key
        if not isinstance(value, list) or len(value) != length:
            raise self.fail(full, f"expected a list of {length} numbers, got {value!r}")
        if not all(is_number(v) for v in value):
            raise self.fail(full, f"expected numbers, got {value!r}")
        if not all(math.isfinite(v) for v in value):
            raise self.fail(full, f"must be finite, got {value!r}")
        return np.asarray(value, dtype=float)

    def limits(self, node: Any, key: str, path: str) -> tuple[np.ndarray, np.ndarray]:
        value = self.get(node, key, path)
        full = f"{path}.{key}" if path else key
        if not isinstance(value, list) or len(value) != N_ACTUATED:
            raise self.fail(full, f"expected {N_ACTUATED} [lower, upper] pairs, got {value!r}")
        lower, upper = [], []
        for i, pair in enumerate(value):
            ok = isinstance(pair, list) and len(pair) == 2
            if not ok or not all(is_number(v) for v in pair):
                raise self.fail(f"{full}[{i}]", f"expected [lower, upper], got {pair!r}")
            if not all(math.isfinite(v) for v in pair):
                raise self.fail(f"{full}[{i}]", f"limits must be finite degrees, got {pair!r}")
            if pair[0] > pair[1]:
                raise self.fail(f"{full}[{i}]", f"lower {pair[0]} is above upper {pair[1]}")
            lower.append(pair[0])
            upper.append(pair[1])
        return np.radians(lower), np.radians(upper)
