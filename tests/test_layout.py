"""The layout rule (import path = file path) and the README's module table stay true."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import inspect
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("architecture", ROOT / "scripts" / "architecture.py")
architecture = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(architecture)
MODULES = architecture.modules()
dotted, imports_of, import_graph = (
    architecture.dotted,
    architecture.imports_of,
    architecture.import_graph,
)
layer_of = architecture.layer_of
MAX_LINES = 400  # longer only with a reason written at the top of the module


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


def test_the_module_table_names_every_module():
    page = (ROOT / "docs" / "architecture.md").read_text()
    missing = [
        str(p.relative_to(ROOT))
        for p in MODULES
        if f"`{p.relative_to(ROOT)}`" not in page and ast.get_docstring(ast.parse(p.read_text()))
    ]
    assert missing == [], "run scripts/architecture.py and update docs/architecture.md's table"


def test_readme_is_short_and_draws_the_layers_as_the_code_has_them():
    readme = (ROOT / "README.md").read_text()
    assert readme.count("\n") <= 350
    drawn = readme.split("<!-- layers -->\n", 1)[1].split("\n<!-- /layers -->", 1)[0]
    assert drawn == architecture.graph(), "run scripts/architecture.py --graph for the README"


def test_readme_and_docs_links_resolve():
    for page in (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))):
        for target in re.findall(r"\]\(([^)#]+\.md)(?:#[^)]*)?\)", page.read_text()):
            assert (page.parent / target).is_file(), f"{page.name}: broken link {target}"


def test_imports_go_down_the_layers():
    """No module imports one of a higher layer (README, "Architecture")."""
    upward = sorted(
        f"{a} -> {b}"
        for a, targets in import_graph().items()
        for b in targets
        if layer_of(b) > layer_of(a)
    )
    assert upward == []


def test_no_import_cycle_between_files():
    graph = import_graph()
    # a package's __init__ importing its own modules is how a package exposes them
    edges = {a: {b for b in bs if not a.startswith(b + ".")} for a, bs in graph.items()}
    cycles, seen = [], set()
    for start in edges:
        stack = [(start, [start])]
        while stack:
            node, path = stack.pop()
            for nxt in edges.get(node, ()):
                if nxt == start:
                    cycles.append(" -> ".join([*path, start]))
                elif nxt not in path and (start, nxt) not in seen:
                    seen.add((start, nxt))
                    stack.append((nxt, [*path, nxt]))
    assert cycles == []


def test_the_layer_test_catches_an_upward_import(tmp_path, monkeypatch):
    """Mutation check: a teleop module that imports the LeRobot glue is reported."""
    bad = ROOT / "dexhand" / "teleop" / "filters.py"
    text = bad.read_text() + "\nfrom dexhand.lerobot_ext import cli  # noqa\n"
    fake = tmp_path / "filters.py"
    fake.write_text(text)
    original = Path.read_text
    monkeypatch.setattr(Path, "read_text", lambda p, *a, **k: original(fake if p == bad else p))
    assert "dexhand.lerobot_ext.cli" in imports_of(bad)
    assert layer_of("dexhand.lerobot_ext.cli") > layer_of(dotted(bad))
