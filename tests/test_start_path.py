"""`glovedrv run`'s start-up does only what the first datagram needs: the modules it imports, the YAML parser
it uses, the synthetic camera's first frame asked for before the source opens."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from glovedrv.cli.main import COMMANDS, command_modules
from glovedrv.profile import io as profile_io
from glovedrv.resources import data_path

# loaded by ``glovedrv run`` only when asked for (another command, --preview, a camera, ...)
NOT_AT_START = (
    "glovedrv.cli.cmd_estimate", "glovedrv.cli.cmd_setup", "glovedrv.cli.cmd_tables", "glovedrv.cli.cmd_bench",
    "glovedrv.cli.cmd_render", "glovedrv.cli.cmd_profile", "glovedrv.setup", "glovedrv.preview", "glovedrv.bench",
)


def _modules_after(code: str, tmp_path: Path) -> set[str]:
    """``sys.modules`` of a fresh interpreter after running ``code`` (a daemon's state in a clean process)."""
    env = {**os.environ, "GLOVEDRV_HOME": str(tmp_path / "home"), "GLOVEDRV_RUNTIME_DIR": str(tmp_path / "rt")}
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys, json; print(json.dumps(sorted(sys.modules)))"],
                         capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path, check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def test_a_command_loads_its_own_module_and_those_extending_it():
    assert command_modules(["run", "--source", "synthetic:demo"]) == ("run",)
    assert command_modules(["-v", "--debug", "status"]) == ("status",)
    assert command_modules(["profile", "setup", "me"]) == ("profile", "setup")  # `profile setup` comes from setup
    for argv in ([], ["--help"], ["--version"], ["no-such-command"]):  # the usage lists every command
        assert command_modules(argv) == COMMANDS


def test_the_daemon_starts_without_the_other_commands_modules(tmp_path):
    mods = _modules_after(
        "from glovedrv.cli.main import main\n"
        "assert main(['run', '--pipeline', 'truth', '--source', 'synthetic:demo', '--render-in-process', "
        "'--frames', '1', '--no-realtime', '--sink', 'none', '--no-control', '--log-file', 'none', "
        "'--stats-interval', '0']) == 0", tmp_path)
    assert "glovedrv.daemon.runner" in mods and "glovedrv.cli.cmd_run" in mods  # it did run
    loaded = sorted(m for m in mods if any(m == n or m.startswith(n + ".") for n in NOT_AT_START))
    assert not loaded, f"imported by `glovedrv run` although the run does not use them: {loaded}"


def test_the_fast_yaml_parser_is_used_when_pyyaml_has_it():
    if not getattr(yaml, "__with_libyaml__", False):
        pytest.skip("this PyYAML was built without libyaml: the pure-Python safe loader is used")
    assert profile_io.SAFE_LOADER is yaml.CSafeLoader


def test_every_shipped_yaml_file_parses_the_same_with_either_parser():
    files = sorted(data_path().rglob("*.yaml"))
    assert len(files) >= 10  # profiles, motions, the table sets' metadata, the thesis reference
    for f in files:
        text = f.read_text(encoding="utf-8")
        assert profile_io.safe_load(text) == yaml.load(text, Loader=yaml.SafeLoader), f  # noqa: S506


@pytest.mark.parametrize("text", ["a: [1, 2\n", "a: 1\n  b: 2\n", "!!python/object/apply:os.system ['true']\n"])
def test_bad_yaml_is_refused_as_by_the_pure_python_parser(text):
    with pytest.raises(yaml.YAMLError):
        yaml.load(text, Loader=yaml.SafeLoader)  # noqa: S506
    with pytest.raises(yaml.YAMLError):
        profile_io.safe_load(text)


def test_the_pipeline_takes_the_table_set_loaded_beside_the_plugins(monkeypatch, hand, camera):
    import glovedrv.pipeline as pipeline_mod
    from glovedrv.cli import cmd_run
    from glovedrv.estimation import tables as tables_mod
    from glovedrv.hookspecs import ComponentContext
    from glovedrv.plugins import collect, get_plugin_manager
    from glovedrv.settings import Settings

    calls: list[object] = []

    def counted(*a, **k):
        calls.append(a)
        return tables_mod.load_tables(tables_mod.data_path("tables", hand.name), hand)

    monkeypatch.setattr(tables_mod, "find_tables", counted)
    monkeypatch.setattr(pipeline_mod, "find_tables", counted)
    ctx = ComponentContext(hand, camera, Settings())
    loading = cmd_run.in_background(cmd_run.find_tables, hand, None)
    registry = collect(get_plugin_manager())
    pipe = cmd_run.make_pipeline("estimator", ctx, registry, loading)
    assert pipe.tables is loading.result() and pipe.tables is not None
    assert len(calls) == 1  # looked for once, on the loading thread
    failing = cmd_run.in_background(tables_mod.load_tables, "/nonexistent/tables", hand)
    with pytest.raises(tables_mod.TableError, match="/nonexistent/tables"):  # an error reaches the caller
        cmd_run.make_pipeline("estimator", ctx, registry, failing)


def test_the_render_process_can_start_before_anything_heavy_is_imported(tmp_path):
    mods = _modules_after("import glovedrv.capture.render_spawn", tmp_path)
    heavy = sorted(m for m in mods if m.split(".")[0] in ("numpy", "cv2", "pydantic", "scipy", "yaml", "pluggy"))
    assert not heavy, f"glovedrv.capture.render_spawn imports {heavy}"
