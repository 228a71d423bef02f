"""The example third-party plugin (plugins/glovedrv-example), loaded through its entry point.

CI installs it with `pip install -e plugins/glovedrv-example`; without that the
entry-point test is skipped with the reason, and the module is still checked by
loading its file through --plugins-dir.
"""

from __future__ import annotations

import csv
import importlib.metadata
from pathlib import Path

import pytest
from test_daemon_doubles import PipelineDouble, SourceDouble

from glovedrv.daemon import Daemon, DaemonConfig
from glovedrv.plugins import collect, get_plugin_manager

EXAMPLE = Path(__file__).resolve().parents[1] / "plugins" / "glovedrv-example"


def installed() -> bool:
    try:
        importlib.metadata.distribution("glovedrv-example")
    except importlib.metadata.PackageNotFoundError:
        return False
    return True


def stream_to_csv(registry, path, n=12):
    sink = registry.sink(f"csv:{path}", None)
    with Daemon(SourceDouble(n=n, fps=100), PipelineDouble(), [sink], config=DaemonConfig(stats_interval_s=0)) as d:
        d.run()
    return d


@pytest.mark.skipif(not installed(), reason="glovedrv-example is not installed "
                                            "(pip install -e plugins/glovedrv-example)")
def test_example_plugin_loads_through_its_entry_point(tmp_path):
    pm = get_plugin_manager(environ={})
    reg = collect(pm)
    assert pm.origins["example_csv"].kind == "entrypoint"
    assert pm.origins["example_csv"].location == f"glovedrv-example=={importlib.metadata.version('glovedrv-example')}"
    assert reg.provided_by[("sink", "csv")] == "example_csv"
    d = stream_to_csv(reg, tmp_path / "out.csv")
    rows = list(csv.reader((tmp_path / "out.csv").open()))
    assert rows[0][:4] == ["seq", "t", "hand", "hand_present"] and len(rows[0]) == 24
    assert len(rows) - 1 == d.processed
    blocked = get_plugin_manager(environ={"GLOVEDRV_BLOCK_PLUGINS": "example_csv"})
    assert "csv" not in collect(blocked).sinks


def test_example_package_declares_the_entry_point():
    text = (EXAMPLE / "pyproject.toml").read_text()
    assert "[project.entry-points.glovedrv]" in text and 'example_csv = "glovedrv_example"' in text


def test_example_module_works_as_a_loose_plugin_file(tmp_path):
    pm = get_plugin_manager(plugins_dir=EXAMPLE / "glovedrv_example", load_builtins=False,
                            load_entrypoints=False, environ={})
    # the package's __init__.py starts with "_" and is skipped as a loose file: nothing loads from there
    assert "csv" not in collect(pm).sinks
    link = tmp_path / "example_csv.py"
    link.write_text((EXAMPLE / "glovedrv_example" / "__init__.py").read_text())
    pm = get_plugin_manager(plugins_dir=tmp_path, load_builtins=False, load_entrypoints=False, environ={})
    reg = collect(pm)
    d = stream_to_csv(reg, tmp_path / "loose.csv", n=5)
    assert len((tmp_path / "loose.csv").read_text().splitlines()) == d.processed + 1
