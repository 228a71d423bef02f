"""``glovedrv bench [NAME ...]``: run the benchmarks that ship in :mod:`glovedrv.bench` (each prints its own medians).

Each benchmark is a module (``glovedrv.bench.<name>``) that also runs on its own
(``python -m glovedrv.bench.<name> --help`` for its options); this command lists them and runs
each in a child process of the same interpreter, so one benchmark's settings (threads, caches)
never leak into the next.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from typing import Any

from glovedrv import bench
from glovedrv.errors import UsageError


def register(sub: Any) -> None:
    p = sub.add_parser("bench", help="run benchmarks (speed and accuracy figures, printed as medians)",
                       description="Run the benchmarks shipped with glovedrv and print their figures. "
                                   "With no NAME, list them.")
    p.add_argument("names", nargs="*", metavar="NAME", help="benchmarks to run ('all' for every one)")
    p.add_argument("--quick", action="store_true", help="pass --quick to benchmarks that support it")
    p.add_argument("--against", metavar="REV_OR_PYTHON",
                   help="pass --against to benchmarks that support it (perf: side by side with a git revision or "
                        "another checkout's python)")
    p.add_argument("--repeats", type=int, metavar="N", help="pass --repeats N to benchmarks that support it")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    found = bench.available()
    if not args.names:
        for name in found:
            print(f"{name:<14} {bench.summary(name)}")
        return 0
    names = found if args.names == ["all"] else args.names
    unknown = [n for n in names if n not in found]
    if unknown:
        raise UsageError(f"unknown benchmark {unknown[0]!r} (available: {', '.join(found)})")
    status = 0
    for n in names:
        module = f"{bench.__name__}.{n}"
        print(f"== {n} (python -m {module})", flush=True)
        extra = ["--quick"] if args.quick and bench.takes_quick(n) else []
        if args.against and bench.takes_option(n, "--against"):
            extra += ["--against", args.against]
        if args.repeats is not None and bench.takes_option(n, "--repeats"):
            extra += ["--repeats", str(args.repeats)]
        status |= subprocess.call([sys.executable, "-m", module, *extra])
    return 1 if status else 0
