"""Run every ``benchmarks/bench_*.py`` module's ``run() -> dict`` and write JSON.

Usage: ``python -m benchmarks.run --out outputs/bench [--only kinematics,bus]``. Each module's
result goes to ``OUT/<name>.json`` and all of them to ``OUT/all.json``; the JSON is printed.
"""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys
import time
from pathlib import Path

import benchmarks


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/bench"))
    parser.add_argument("--only", default="", help="comma-separated benchmark names")
    args = parser.parse_args()
    only = {s for s in args.only.split(",") if s}
    args.out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict] = {}
    failed = False
    for info in sorted(pkgutil.iter_modules(benchmarks.__path__), key=lambda m: m.name):
        if not info.name.startswith("bench_"):
            continue
        name = info.name.removeprefix("bench_")
        if only and name not in only:
            continue
        print(f"[bench] {name} ...", file=sys.stderr, flush=True)
        start = time.perf_counter()
        try:
            result = importlib.import_module(f"benchmarks.{info.name}").run()
        except Exception as err:  # one failing benchmark must not hide the others
            failed = True
            result = {"error": f"{type(err).__name__}: {err}"}
        result["wall_s"] = round(time.perf_counter() - start, 3)
        results[name] = result
        (args.out / f"{name}.json").write_text(json.dumps(result, indent=2))
    (args.out / "all.json").write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
