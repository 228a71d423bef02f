"""Benchmarks that ship with glovedrv; each prints medians over repeated runs.

Each module ``glovedrv.bench.<name>`` has a ``main()`` and runs as a script:
``python -m glovedrv.bench.<name> --help`` or ``glovedrv bench <name>``.
"""

from __future__ import annotations

import ast
import pkgutil

__all__ = ["available", "p90", "summary", "takes_option", "takes_quick"]


def p90(values: list[float]) -> float:
    """The benches' 90th percentile: the sorted value at index int(0.9 * (n - 1)) (no interpolation)."""
    return sorted(values)[int(0.9 * (len(values) - 1))]


def available() -> list[str]:
    """Names of the shipped benchmarks, sorted."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def _source(name: str) -> str:
    from importlib import resources

    return resources.files(__name__).joinpath(f"{name}.py").read_text(encoding="utf-8")


def summary(name: str) -> str:
    """The first line of a benchmark's docstring (read without importing it)."""
    doc = ast.get_docstring(ast.parse(_source(name))) or ""
    return doc.strip().splitlines()[0] if doc.strip() else ""


def takes_quick(name: str) -> bool:
    """Whether the benchmark accepts ``--quick``."""
    return takes_option(name, "--quick")


def takes_option(name: str, option: str) -> bool:
    """Whether the benchmark declares the command-line option ``option`` (read without importing it)."""
    return f'"{option}"' in _source(name)
