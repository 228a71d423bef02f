"""``glovedrv bench [NAME ...]``: run the benchmarks in tools/ (each prints its own medians).

The benchmarks are scripts (``tools/bench_<name>.py``) so they can be run
directly too; this command lists and runs them with the same interpreter.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path
from typing import Any

from glovedrv.errors import UsageError

TOOLS = Path(__file__).resolve().parents[2] / "tools"


def available() -> dict[str, Path]:
    return {p.stem.removeprefix("bench_"): p for p in sorted(TOOLS.glob("bench_*.py"))}


def register(sub: Any) -> None:
    p = sub.add_parser("bench", help="run benchmarks (speed and accuracy figures, printed as medians)",
                       description="Run the benchmark scripts in tools/ and print their figures. "
                                   "With no NAME, list them.")
    p.add_argument("names", nargs="*", metavar="NAME", help="benchmarks to run ('all' for every one)")
    p.add_argument("--quick", action="store_true", help="pass --quick to benchmarks that support it")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    found = available()
    if not found:
        raise UsageError(f"no benchmarks found in {TOOLS} (they ship with a source checkout)")
    if not args.names:
        for name, path in found.items():
            doc = (path.read_text(encoding="utf-8").split('"""')[1:2] or [""])[0].strip().splitlines()
            print(f"{name:<14} {doc[0] if doc else ''}")
        return 0
    names = list(found) if args.names == ["all"] else args.names
    unknown = [n for n in names if n not in found]
    if unknown:
        raise UsageError(f"unknown benchmark {unknown[0]!r} (available: {', '.join(found)})")
    status = 0
    for n in names:
        print(f"== {n} ({found[n].relative_to(TOOLS.parent)})", flush=True)
        extra = ["--quick"] if args.quick and "--quick" in found[n].read_text(encoding="utf-8") else []
        status |= subprocess.call([sys.executable, str(found[n]), *extra])
    return 1 if status else 0
