"""The layout rule (import path = file path) and the README's module table stay true."""

from __future__ import annotations

import ast
import importlib
import inspect
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODULES = sorted(
    p for pkg in ("dexhand", "lerobot_robot_dexhand") for p in (ROOT / pkg).rglob("*.py")
)
MAX_LINES = 400  # longer only with a reason written at the top of the module


def dotted(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_import_path_is_the_file_path(path):
    if path.name == "__main__.py":
        pytest.skip("runs the CLI on import")
    module = importlib.import_module(dotted(path))
    assert Path(inspect.getfile(module)).resolve() == path.resolve()


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_module_has_a_job_and_a_reasonable_size(path):
    source = path.read_text()
    doc = ast.get_docstring(ast.parse(source)) or ""
    if path.name != "__init__.py" or source.strip():
        assert doc, f"{path}: no module docstring saying its job"
    lines = source.count("\n")
    if lines > MAX_LINES:
        assert re.search(r"(?i)reason for the length", doc), f"{path}: {lines} lines, no reason"


def test_readme_names_every_module():
    readme = (ROOT / "README.md").read_text()
    missing = [
        str(p.relative_to(ROOT))
        for p in MODULES
        if f"`{p.relative_to(ROOT)}`" not in readme and ast.get_docstring(ast.parse(p.read_text()))
    ]
    assert missing == [], "run scripts/architecture.py and update the README's module table"
