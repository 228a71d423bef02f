"""No import cycle among glovedrv's modules: the imports every module runs when it is loaded (module level,
outside ``if TYPE_CHECKING:``) form a directed graph without a cycle.

The graph is read from the source with :mod:`ast` (nothing is imported). Importing ``glovedrv.a.b`` from
outside package ``glovedrv.a`` runs ``glovedrv/a/__init__.py`` as well, so that counts as an edge too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import glovedrv

ROOT = Path(glovedrv.__file__).parent


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = p.relative_to(ROOT.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


def _load_time_imports(tree: ast.Module) -> list[ast.Import | ast.ImportFrom]:
    """Import statements that run when the module is loaded: module and class bodies, their ``if`` / ``try``
    / ``with`` blocks; not function bodies, not ``if TYPE_CHECKING:``."""
    found: list[ast.Import | ast.ImportFrom] = []

    def walk(stmts: list[ast.stmt]) -> None:
        for s in stmts:
            if isinstance(s, (ast.Import, ast.ImportFrom)):
                found.append(s)
            elif isinstance(s, ast.If):
                if "TYPE_CHECKING" not in ast.unparse(s.test):
                    walk(s.body)
                walk(s.orelse)
            elif isinstance(s, ast.Try):
                walk(s.body)
                walk(s.orelse)
                walk(s.finalbody)
                for h in s.handlers:
                    walk(h.body)
            elif isinstance(s, (ast.With, ast.ClassDef)):
                walk(s.body)

    walk(tree.body)
    return found


def import_graph() -> dict[str, set[str]]:
    mods = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for s in _load_time_imports(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(s, ast.Import):
                targets.update(a.name for a in s.names)
                continue
            base = s.module or ""
            if s.level:
                up = package.split(".")[: len(package.split(".")) - s.level + 1]
                base = ".".join([*up, base] if base else up)
            targets.update(f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in s.names)
        edges = set()
        for t in targets:
            while t and t not in mods:
                t = t.rpartition(".")[0]
            while t.startswith("glovedrv"):  # the module and the packages above it that are not the importer's
                if t != name and not (name + ".").startswith(t + "."):
                    edges.add(t)
                t = t.rpartition(".")[0]
        graph[name] = edges
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a list of nodes (first == last), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(v: str) -> list[str] | None:
        state[v] = 1
        path.append(v)
        for w in sorted(graph.get(v, ())):
            if state.get(w) == 1:
                return [*path[path.index(w):], w]
            if w not in state and (got := visit(w)) is not None:
                return got
        path.pop()
        state[v] = 2
        return None

    for v in sorted(graph):
        if v not in state and (got := visit(v)) is not None:
            return got
    return None


def test_the_checker_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_the_graph_is_read():
    g = import_graph()
    assert "glovedrv.pipeline" in g and "glovedrv.limits" in g["glovedrv.pipeline"]
    assert "glovedrv.profile" in g["glovedrv.limits"]  # `from glovedrv.profile.models import ...` runs the package


def test_no_import_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])
