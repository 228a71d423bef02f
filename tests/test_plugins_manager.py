"""Plugin manager: built-ins, plugin dir, entry points, blocking, isolation, collect()."""

from __future__ import annotations

import logging
import sys
import textwrap

import pytest

from glovedrv.errors import PluginError, UsageError
from glovedrv.hookspecs import hookimpl
from glovedrv.plugins import (
    DEFAULT_PLUGINS,
    call_lifecycle,
    collect,
    get_plugin_manager,
    plugin_table,
    register_inline,
)

EMPTY_ENV: dict[str, str] = {}


def bare_pm(**kw):
    return get_plugin_manager(load_builtins=False, load_entrypoints=False, environ=EMPTY_ENV, **kw)


class SinkPlugin:
    def __init__(self, name="thing", factory=None):
        self.name = name
        self.factory = factory or (lambda url, ctx: ("sink", url))

    @hookimpl
    def glovedrv_register_sinks(self, register):
        register(self.name, self.factory)


class AllKinds:
    @hookimpl
    def glovedrv_register_sources(self, register):
        register("src", lambda spec, ctx: ("source", spec))

    @hookimpl
    def glovedrv_register_sinks(self, register):
        register("snk", lambda url, ctx: ("sink", url))

    @hookimpl
    def glovedrv_register_feature_extractors(self, register):
        register("fx", lambda ctx: "extractor")

    @hookimpl
    def glovedrv_register_occlusion_strategies(self, register):
        register("strat", lambda ctx: "strategy")


def test_builtins_register_through_the_same_hooks():
    pm = get_plugin_manager(load_entrypoints=False, environ=EMPTY_ENV)
    reg = collect(pm)
    names = {n for n, _ in pm.list_name_plugin()}
    assert "glovedrv.sinks.udp" in names
    assert reg.provided_by[("sink", "udp")] == "glovedrv.sinks.udp"
    assert set(names) <= set(DEFAULT_PLUGINS)
    assert pm.origins["glovedrv.sinks.udp"].kind == "builtin"


def test_collect_builds_typed_maps_for_all_four_kinds():
    pm = bare_pm()
    register_inline(pm, AllKinds(), "all")
    reg = collect(pm)
    assert reg.source("src:abc", None) == ("source", "abc")
    assert reg.sink("snk://x", None) == ("sink", "snk://x")
    assert reg.extractors["fx"](None) == "extractor"
    assert reg.strategies["strat"](None) == "strategy"
    assert sorted(reg.by_plugin()["all"]) == ["extractor fx", "sink snk", "source src", "strategy strat"]
    with pytest.raises(TypeError):
        reg.sinks["new"] = lambda u, c: None  # read-only


def test_unknown_scheme_is_a_usage_error_listing_the_known_ones():
    pm = bare_pm()
    register_inline(pm, SinkPlugin("thing"), "p")
    reg = collect(pm)
    with pytest.raises(UsageError, match="unknown sink scheme 'nope'.*thing"):
        reg.sink("nope://x", None)
    with pytest.raises(UsageError, match="unknown source scheme"):
        reg.source("camera:0", None)


def test_a_plugin_raising_in_a_register_hook_is_isolated(caplog):
    class Broken:
        @hookimpl
        def glovedrv_register_sinks(self, register):
            register("half", lambda u, c: None)
            raise RuntimeError("kaboom")

    pm = bare_pm()
    register_inline(pm, Broken(), "broken")
    register_inline(pm, SinkPlugin("good"), "good")
    with caplog.at_level(logging.ERROR):
        reg = collect(pm)
    assert "good" in reg.sinks and "half" not in reg.sinks
    assert [(f.name, f.stage) for f in reg.failures] == [("broken", "glovedrv_register_sinks")]
    assert "broken" in caplog.text and "kaboom" in caplog.text


def test_invalid_registrations_are_rejected():
    pm = bare_pm()
    register_inline(pm, SinkPlugin("", lambda u, c: None), "emptyname")
    register_inline(pm, SinkPlugin("x", factory="not callable"), "notcallable")
    reg = collect(pm)
    assert dict(reg.sinks) == {}
    assert {f.name for f in reg.failures} == {"emptyname", "notcallable"}


def test_duplicate_name_later_wins_with_warning(caplog):
    pm = bare_pm()
    register_inline(pm, SinkPlugin("udp", lambda u, c: "first"), "first")
    register_inline(pm, SinkPlugin("udp", lambda u, c: "second"), "second")
    with caplog.at_level(logging.WARNING):
        reg = collect(pm)
    assert reg.sink("udp://x", None) == "second"
    assert reg.provided_by[("sink", "udp")] == "second"
    assert "replaces" in caplog.text and "first" in caplog.text


def test_tryfirst_wins_over_later_plain_registration():
    class Preferred:
        @hookimpl(tryfirst=True)
        def glovedrv_register_sinks(self, register):
            register("udp", lambda u, c: "preferred")

    pm = bare_pm()
    register_inline(pm, Preferred(), "preferred")
    register_inline(pm, SinkPlugin("udp", lambda u, c: "plain"), "plain")
    assert collect(pm).sink("udp://x", None) == "preferred"


def test_unknown_hook_name_is_rejected_by_check_pending(caplog):
    class Typo:
        @hookimpl
        def glovedrv_register_sink(self, register):  # missing "s"
            pass

    pm = bare_pm()
    with caplog.at_level(logging.ERROR):
        assert not register_inline(pm, Typo(), "typo")
    assert not pm.has_plugin("typo")
    assert pm.failures[0].stage == "validate" and "glovedrv_register_sink" in pm.failures[0].error
    pm.check_pending()  # nothing pending left behind
    strict = bare_pm(strict=True)
    with pytest.raises(PluginError, match="unknown hook"):
        register_inline(strict, Typo(), "typo")


def test_wrong_hook_signature_is_isolated():
    class BadArgs:
        @hookimpl
        def glovedrv_register_sinks(self, register, extra):
            pass

    pm = bare_pm()
    assert not register_inline(pm, BadArgs(), "badargs")
    assert pm.failures and pm.failures[0].stage == "register"
    assert not pm.has_plugin("badargs")


def write(path, text):
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def test_plugins_dir_loads_loose_files_and_isolates_broken_ones(tmp_path, caplog):
    write(tmp_path / "mysink.py", """
        from glovedrv.hookspecs import hookimpl

        @hookimpl
        def glovedrv_register_sinks(register):
            register("mine", lambda url, ctx: "mine")
    """)
    write(tmp_path / "broken.py", "raise ImportError('broken on purpose')\n")
    write(tmp_path / "_private.py", "raise SystemExit('must not be imported')\n")
    with caplog.at_level(logging.ERROR):
        pm = get_plugin_manager(plugins_dir=tmp_path, load_builtins=False, load_entrypoints=False,
                                environ=EMPTY_ENV)
    reg = collect(pm)
    assert reg.sink("mine:x", None) == "mine"
    assert pm.origins["mysink"].kind == "file" and pm.origins["mysink"].location.endswith("mysink.py")
    assert [(f.name, f.stage) for f in pm.failures] == [("broken", "import")]
    assert "broken on purpose" in caplog.text


def test_plugins_dir_from_env_and_missing_dir_error(tmp_path):
    write(tmp_path / "envsink.py", """
        from glovedrv.hookspecs import hookimpl

        @hookimpl
        def glovedrv_register_sinks(register):
            register("env", lambda url, ctx: "env")
    """)
    pm = get_plugin_manager(load_builtins=False, load_entrypoints=False,
                            environ={"GLOVEDRV_PLUGINS_DIR": str(tmp_path)})
    assert "env" in collect(pm).sinks
    with pytest.raises(PluginError, match="plugin directory not found"):
        get_plugin_manager(plugins_dir=tmp_path / "nope", load_builtins=False, load_entrypoints=False,
                           environ=EMPTY_ENV)


def test_blocking_by_argument_and_env(tmp_path):
    pm = get_plugin_manager(load_entrypoints=False, blocked=("udp",), environ=EMPTY_ENV)
    assert "udp" not in collect(pm).sinks
    pm = get_plugin_manager(load_entrypoints=False, environ={"GLOVEDRV_BLOCK_PLUGINS": "x, glovedrv.sinks.udp"})
    assert "udp" not in collect(pm).sinks
    write(tmp_path / "blockme.py", "raise SystemExit('blocked plugins are not imported')\n")
    pm = get_plugin_manager(plugins_dir=tmp_path, load_builtins=False, load_entrypoints=False,
                            environ={"GLOVEDRV_BLOCK_PLUGINS": "blockme"})
    assert not pm.failures


def test_builtin_that_raises_on_import_is_logged_and_skipped(monkeypatch, caplog):
    import glovedrv.plugins as gp

    monkeypatch.setattr(gp, "DEFAULT_PLUGINS", ("glovedrv.sinks.udp", "tests_nonexistent_builtin",
                                                 "glovedrv_test_raising_builtin"))

    class Finder:
        def find_spec(self, name, path=None, target=None):
            if name == "glovedrv_test_raising_builtin":
                import importlib.util

                class Loader:
                    def create_module(self, spec):
                        return None

                    def exec_module(self, module):
                        raise ValueError("import-time bug")

                return importlib.util.spec_from_loader(name, Loader())
            return None

    monkeypatch.setattr(sys, "meta_path", [Finder(), *sys.meta_path])
    with caplog.at_level(logging.DEBUG, logger="glovedrv.plugins"):
        pm = get_plugin_manager(load_entrypoints=False, environ=EMPTY_ENV)
    assert "udp" in collect(pm).sinks
    assert [(f.name, f.stage) for f in pm.failures] == [("glovedrv_test_raising_builtin", "import")]
    assert "tests_nonexistent_builtin is not part of this checkout" in caplog.text


def test_entry_points_load_from_a_distribution(tmp_path, monkeypatch):
    """A fake installed distribution (dist-info on sys.path) with one good and one broken entry point."""
    dist = tmp_path / "fakeglove-1.2.3.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fakeglove\nVersion: 1.2.3\n")
    (dist / "entry_points.txt").write_text("[glovedrv]\nfake = fakeglove_mod\nbad = fakeglove_missing_mod\n")
    write(tmp_path / "fakeglove_mod.py", """
        from glovedrv.hookspecs import hookimpl

        @hookimpl
        def glovedrv_register_sources(register):
            register("fake", lambda spec, ctx: "fake source " + spec)
    """)
    monkeypatch.syspath_prepend(str(tmp_path))
    pm = get_plugin_manager(load_builtins=False, environ=EMPTY_ENV)
    reg = collect(pm)
    assert reg.source("fake:1", None) == "fake source 1"
    assert pm.origins["fake"].kind == "entrypoint" and pm.origins["fake"].location == "fakeglove==1.2.3"
    assert ("bad", "import") in [(f.name, f.stage) for f in pm.failures]
    rows = {r["name"]: r for r in plugin_table(pm, reg)}
    assert rows["fake"]["version"] == "1.2.3" and rows["fake"]["registers"] == ["source fake"]
    pm2 = get_plugin_manager(load_builtins=False, blocked=("fake",), environ=EMPTY_ENV)
    assert "fake" not in collect(pm2).sources


def test_lifecycle_hooks_are_called_and_isolated(caplog):
    calls = []

    class Good:
        @hookimpl
        def glovedrv_startup(self, ctx):
            calls.append(("startup", ctx))

        @hookimpl
        def glovedrv_profile_loaded(self, ctx, reason):
            calls.append(("profile", reason))

        @hookimpl
        def glovedrv_shutdown(self, reason):
            calls.append(("shutdown", reason))

    class Bad:
        @hookimpl
        def glovedrv_shutdown(self, reason):
            raise RuntimeError("shutdown bug")

    pm = bare_pm()
    register_inline(pm, Bad(), "bad")
    register_inline(pm, Good(), "good")
    assert call_lifecycle(pm, "glovedrv_startup", ctx="C") == []
    call_lifecycle(pm, "glovedrv_profile_loaded", ctx="C", reason="reload")
    with caplog.at_level(logging.ERROR):
        fails = call_lifecycle(pm, "glovedrv_shutdown", reason="frames")
    assert calls == [("startup", "C"), ("profile", "reload"), ("shutdown", "frames")]
    assert [f.name for f in fails] == ["bad"] and "shutdown bug" in caplog.text


def test_plugins_command_lists_origins_and_failures(tmp_path, capsys):
    from glovedrv.cli.main import main

    write(tmp_path / "listed.py", """
        from glovedrv.hookspecs import hookimpl

        @hookimpl
        def glovedrv_register_sinks(register):
            register("listed", lambda url, ctx: None)
    """)
    write(tmp_path / "oops.py", "raise RuntimeError('oops on import')\n")
    assert main(["plugins", "--plugins-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "glovedrv.sinks.udp  (built-in)" in out and "registers: sink udp" in out
    assert f"listed  (file {tmp_path / 'listed.py'})" in out and "registers: sink listed" in out
    assert "FAILED oops: import: RuntimeError: oops on import" in out
    assert main(["plugins", "--plugins-dir", str(tmp_path), "--strict"]) == 2
