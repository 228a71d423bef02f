"""Fault suite, plugins: raising on load, on start, on every frame, or hanging.

A real ``glovedrv run`` subprocess loads a plugin directory holding one broken plugin
per fault next to a healthy UDP sink. What must hold: exit status 0, each broken
plugin named in the log, and the stream to the healthy sink goes on.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap

import pytest
from test_daemon_doubles import UdpCollector

from glovedrv.sinks.protocol import decode

PLUGINS = {
    "bad_import": "raise RuntimeError('bad_import: broken at import')\n",
    "bad_register": '''
        from glovedrv.hookspecs import hookimpl

        @hookimpl
        def glovedrv_register_sinks(register):
            raise RuntimeError("bad_register: cannot register")
    ''',
    "bad_start": '''
        from glovedrv.hookspecs import hookimpl

        @hookimpl
        def glovedrv_startup(ctx):
            raise RuntimeError("bad_start: startup failed")

        @hookimpl
        def glovedrv_profile_loaded(ctx, reason):
            raise RuntimeError("bad_start: profile hook failed")
    ''',
    "every_frame": '''
        from glovedrv.errors import SinkError
        from glovedrv.hookspecs import hookimpl

        class Boom:
            name = "boom:"
            def open(self): pass
            def send(self, estimate): raise RuntimeError("every_frame: send always fails")
            def close(self): pass

        @hookimpl
        def glovedrv_register_sinks(register):
            register("boom", lambda url, ctx: Boom())
    ''',
    "hangs": '''
        import time
        from glovedrv.hookspecs import hookimpl

        class Hang:
            name = "hang:"
            def open(self): pass
            def send(self, estimate): time.sleep(3600)
            def close(self): pass

        @hookimpl
        def glovedrv_register_sinks(register):
            register("hang", lambda url, ctx: Hang())
    ''',
    "bad_strategy": '''
        from glovedrv.hookspecs import hookimpl

        class Raises:
            def estimate(self, ctx, fingers): raise ZeroDivisionError("bad_strategy: every frame")
            def reset(self): pass

        @hookimpl
        def glovedrv_register_occlusion_strategies(register):
            register("ik", lambda ctx: Raises())  # overrides the built-in (a new name is never asked)
            register("unbuildable", lambda ctx: 1 / 0)
    ''',
}


def _plugin_dir(tmp_path):
    d = tmp_path / "plugins"
    d.mkdir()
    for name, src in PLUGINS.items():
        (d / f"{name}.py").write_text(textwrap.dedent(src))
    return d


def _run(tmp_path, pipeline: str, frames: int, extra=()):
    env = {**os.environ, "GLOVEDRV_RUNTIME_DIR": str(tmp_path / "rt"), "GLOVEDRV_HOME": str(tmp_path / "home")}
    with UdpCollector() as col:
        proc = subprocess.run(
            [sys.executable, "-m", "glovedrv", "run", "--plugins-dir", str(_plugin_dir(tmp_path)),
             "--source", "synthetic:open_to_fist", "--no-realtime", "--pipeline", pipeline,
             "--frames", str(frames), "--stats-interval", "0", "--sink", f"udp://127.0.0.1:{col.port}",
             "--sink", "boom:", "--sink", "hang:", *extra],
            capture_output=True, text=True, env=env, timeout=90)
        col.wait_for(frames // 2, 2.0)
        return proc, [decode(b) for _, b in col.packets]


def test_broken_plugins_are_isolated_by_name_and_the_stream_goes_on(tmp_path):
    proc, packets = _run(tmp_path, "truth", 80)
    err = proc.stderr
    assert proc.returncode == 0, err[-2000:]
    assert len(packets) >= 60  # the healthy sink got the stream
    assert "plugin bad_import: import failed" in err and "broken at import" in err
    assert "bad_register: cannot register" in err and "bad_register" in err
    assert "plugin bad_start: glovedrv_startup raised" in err
    assert "plugin bad_start: glovedrv_profile_loaded raised" in err
    assert "sink boom:" in err and "every_frame: send always fails" in err
    assert "sink hang:: still blocked" in err and "abandoned" in err  # the hung sink, at shutdown
    assert "Traceback" not in err


@pytest.mark.skipif(importlib.util.find_spec("glovedrv.pipeline") is None, reason="no estimator in this checkout")
def test_a_strategy_raising_on_every_frame_is_isolated_with_its_name(tmp_path):
    proc, packets = _run(tmp_path, "estimator", 15)
    err = proc.stderr
    assert proc.returncode == 0, err[-2000:]
    assert len(packets) >= 8
    assert "occlusion strategy 'ik' failed" in err and "bad_strategy: every frame" in err
    assert "'unbuildable' could not be built" in err
    assert "Traceback" not in err


def test_a_lifecycle_hook_that_hangs_is_abandoned_and_the_others_still_run(monkeypatch, caplog):
    """Before the fix a plugin sleeping in glovedrv_shutdown kept `glovedrv run --frames N` alive forever."""
    import time

    from glovedrv import plugins
    from glovedrv.hookspecs import hookimpl

    monkeypatch.setattr(plugins, "LIFECYCLE_TIMEOUT_S", 0.3)
    seen = []

    class Hangs:
        @hookimpl
        def glovedrv_shutdown(self, reason):
            time.sleep(30)

    class Fine:
        @hookimpl
        def glovedrv_shutdown(self, reason):
            seen.append(reason)

    pm = plugins.get_plugin_manager(load_builtins=False, load_entrypoints=False, environ={})
    plugins.register_inline(pm, Hangs(), "hangs")
    plugins.register_inline(pm, Fine(), "fine")
    t0 = time.monotonic()
    fails = plugins.call_lifecycle(pm, "glovedrv_shutdown", reason="frames")
    assert time.monotonic() - t0 < 2.0
    assert [f.name for f in fails] == ["hangs"] and "abandoned" in fails[0].error
    assert seen == ["frames"]
    assert "plugin hangs: glovedrv_shutdown" in caplog.text
