"""Every hook spec has a docs/plugins.md entry and a test; every documented hook exists (datasette's rule)."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest

from glovedrv import hookspecs
from glovedrv.plugins import hook_names

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "plugins.md").read_text(encoding="utf-8")
THIS = Path(__file__).name


def documented_hooks() -> set[str]:
    return set(re.findall(r"^#{2,4} `(glovedrv_\w+)`", DOC, flags=re.M))


def test_there_are_hooks_to_check():
    assert {"glovedrv_register_sources", "glovedrv_register_sinks", "glovedrv_startup",
            "glovedrv_shutdown"} <= set(hook_names())


@pytest.mark.parametrize("hook", hook_names())
def test_hook_has_a_docs_entry(hook):
    assert hook in documented_hooks(), f"docs/plugins.md has no '### `{hook}`' section"


@pytest.mark.parametrize("hook", hook_names())
def test_hook_is_used_by_a_test(hook):
    users = [p.name for p in (ROOT / "tests").glob("test_*.py")
             if p.name != THIS and re.search(rf"def {hook}\(", p.read_text(encoding="utf-8"))]
    assert users, f"no test implements {hook}"


@pytest.mark.parametrize("hook", hook_names())
def test_hook_spec_is_typed_and_documented(hook):
    fn = getattr(hookspecs, hook)
    assert fn.__doc__ and "Called" in fn.__doc__, f"{hook}: docstring must say when it is called"
    sig = inspect.signature(fn)
    assert all(p.annotation is not inspect.Parameter.empty for p in sig.parameters.values()), hook


def test_no_documented_hook_is_stale():
    assert documented_hooks() <= set(hook_names())
