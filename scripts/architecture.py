"""Print the README's module table: one row per module, its job from its docstring's first line.

Usage: ``python scripts/architecture.py`` (from the repository root); paste between the
``<!-- modules -->`` markers of README.md. ``tests/test_layout.py`` checks that every module
of ``dexhand/`` and ``lerobot_robot_dexhand/`` has its row.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dexhand", "lerobot_robot_dexhand")


def modules() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def dotted(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


# The layers of the package, bottom to top: a module may import its own layer and the ones
# below, never one above (every import counts, also those inside functions);
# tests/test_layout.py enforces it and the README's picture (graph()) draws it.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("dexhand", "dexhand.errors", "dexhand.lerobot_compat", "dexhand.tasks", "dexhand.dataset",
     "dexhand.configs"),
    ("dexhand.robots",),
    ("dexhand.envs",),
    ("dexhand.teleop",),
    ("dexhand.people",),
    ("dexhand.design", "dexhand.policies"),
    ("dexhand.lerobot_ext", "dexhand.__main__"),
    ("lerobot_robot_dexhand",),
)  # fmt: skip


def layer_of(module: str) -> int:
    """The layer of a dotted module name: its longest listed prefix."""
    best, rank = "", -1
    for i, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and len(name) > len(best):
                best, rank = name, i
    assert rank >= 0, f"{module} is in no layer of tests/test_layout.py"
    return rank


def imports_of(path: Path) -> set[str]:
    """The project modules ``path`` imports (any ``import``, at any depth), as dotted names."""
    known = {dotted(p) for p in modules()}
    pkg = dotted(path) if path.name == "__init__.py" else dotted(path).rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            names = [f"{base}.{a.name}" for a in node.names] + [base]
        else:
            continue
        for name in names:
            while name and name not in known:
                name = name.rpartition(".")[0]
            if name and name != dotted(path):
                out.add(name)
    return out


def import_graph() -> dict[str, set[str]]:
    return {dotted(p): imports_of(p) for p in modules()}


def _part(module: str) -> str:
    """The layer entry a module belongs to (its longest listed prefix)."""
    names = [n for layer in LAYERS for n in layer if module == n or module.startswith(n + ".")]
    return max(names, key=len)


def graph() -> str:
    """The README's architecture picture: each layer's parts, bottom to top, and an arrow
    where a part imports another, as a Mermaid flowchart."""
    edges: dict[tuple[str, str], int] = {}
    for a, targets in import_graph().items():
        for b in {_part(t) for t in targets}:
            if b != _part(a) and b != "dexhand":
                edges[(_part(a), b)] = edges.get((_part(a), b), 0) + 1

    def node(name: str) -> str:
        return name.replace(".", "_")

    lines = ["```mermaid", "flowchart BT"]
    for i, layer in enumerate(LAYERS):
        parts = [n for n in layer if n != "dexhand"]
        lines.append(f"  subgraph L{i}[layer {i}]")
        lines += [f"    {node(n)}[{n.removeprefix('dexhand.')}]" for n in parts]
        lines.append("  end")
    lines += [f"  {node(a)} --> {node(b)}" for a, b in sorted(edges)]
    lines.append("```")
    return "\n".join(lines)


def job(path: Path) -> str:
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    return doc.strip().split("\n\n")[0].replace("\n", " ").replace("|", "\\|")


def table() -> str:
    rows = ["| module | job |", "|---|---|"]
    for p in modules():
        if p.name == "__init__.py" and not job(p):
            continue
        rows.append(f"| `{p.relative_to(ROOT)}` | {job(p)} |")
    return "\n".join(rows)


if __name__ == "__main__":
    import sys

    print(graph() if "--graph" in sys.argv else table())
