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
    print(table())
