"""The control socket: permissions, status/reload/switch/stop, `glovedrv status`, stale sockets."""

from __future__ import annotations

import json
import os
import socket
import stat
import threading
import time

import pytest
from test_daemon_doubles import ListSink, PipelineDouble, SourceDouble

from glovedrv.cli.main import main
from glovedrv.daemon import Components, ControlServer, ControlUnavailable, Daemon, DaemonConfig, request, socket_path
from glovedrv.errors import ProfileError, UsageError
from glovedrv.hookspecs import ComponentContext, hookimpl
from glovedrv.plugins import get_plugin_manager, register_inline
from glovedrv.profile.io import load_camera_profile, load_hand_profile


@pytest.fixture
def rt(tmp_path, monkeypatch):
    d = tmp_path / "rt"
    monkeypatch.setenv("GLOVEDRV_RUNTIME_DIR", str(d))
    return d


@pytest.fixture(scope="module")
def ctx():
    return ComponentContext(load_hand_profile("default_right"), load_camera_profile("webcam_640x480"), {})


BOUND_S = 30.0  # every wait ends when its condition holds; this only bounds a failure


def until(cond, timeout_s: float = BOUND_S) -> bool:
    """Whether ``cond()`` came true within ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


class Running:
    """A daemon running on a background thread (signals are main-thread only, so none are installed)."""

    def __init__(self, daemon):
        self.d = daemon
        self.t = threading.Thread(target=self._run, daemon=True)
        self.reason = None

    def _run(self):
        with self.d:
            self.reason = self.d.run()

    def __enter__(self):
        self.t.start()
        assert until(lambda: self.d.processed >= 3), "the daemon did not stream"
        return self.d

    def __exit__(self, *exc):
        self.d.stop("test end")
        self.t.join(BOUND_S)


def test_socket_is_private_and_answers_status(rt, ctx):
    path = socket_path()
    d = Daemon(SourceDouble(n=None, fps=100), PipelineDouble(), [ListSink("s1")], ctx=ctx,
               config=DaemonConfig(control_path=path, stats_interval_s=0))
    with Running(d):
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
        assert stat.S_IMODE(os.stat(path.parent).st_mode) == 0o700
        ans = request({"cmd": "status"}, path=path)
        st = ans["status"]
        assert ans["ok"] and st["profile"] == "default_right" and st["camera"] == "webcam_640x480"
        assert st["pipeline"]["estimates"] >= 3 and st["sinks"][0]["name"] == "s1"
        ans = request({"cmd": "dance"}, path=path)
        assert ans == {"ok": False, "error": "unknown command 'dance' (status, reload, switch, stop)"}
    assert not path.exists()  # removed at shutdown


def test_malformed_requests_get_an_error_not_a_crash(rt, ctx):
    path = socket_path()
    d = Daemon(SourceDouble(n=None, fps=100), PipelineDouble(), [], ctx=ctx,
               config=DaemonConfig(control_path=path, stats_interval_s=0))
    with Running(d):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(str(path))
        s.sendall(b"not json\n[1, 2]\n" + json.dumps({"cmd": "status"}).encode() + b"\n")
        f = s.makefile("rb")
        answers = [json.loads(f.readline()) for _ in range(3)]
        # this client stays connected: the daemon must still answer others and stop promptly
        assert request({"cmd": "status"}, path=path, timeout_s=BOUND_S)["ok"]
        assert [a["ok"] for a in answers] == [False, False, True]
        assert "not JSON" in answers[0]["error"]
    f.close()
    s.close()


def test_status_command_prints_and_stops_the_daemon(rt, ctx, capsys):
    d = Daemon(SourceDouble(n=None, fps=100), PipelineDouble(), [ListSink("mysink")], ctx=ctx,
               config=DaemonConfig(control_path=socket_path(), stats_interval_s=0))
    with Running(d) as running:
        assert main(["status"]) == 0
        out = capsys.readouterr().out
        assert "profile default_right" in out and "sink     mysink [ok]" in out and "pipeline" in out
        assert main(["status", "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["source"]["name"] == "double"
        assert main(["status", "--stop"]) == 0
        assert until(lambda: running.stop_reason == "control stop"), running.stop_reason


def test_status_without_a_daemon_exits_1(rt, capsys):
    assert main(["status"]) == 1
    assert "no daemon running" in capsys.readouterr().err


def test_reload_and_switch_via_control(rt, ctx):
    calls = []
    loaded = []

    class Hooks:
        @hookimpl
        def glovedrv_profile_loaded(self, ctx, reason):
            loaded.append((ctx.hand.name, reason))

    pm = get_plugin_manager(load_builtins=False, load_entrypoints=False, environ={})
    register_inline(pm, Hooks(), "hooks")
    pipelines = []

    def reloader(profile, camera):
        calls.append((profile, camera))
        if profile == "broken":
            raise ProfileError("must be > 0 (got -3)", path="broken.yaml", key="fingers.index.lengths_mm.proximal")
        hand = load_hand_profile(profile or "default_right")
        p = PipelineDouble()
        pipelines.append(p)
        return Components(ComponentContext(hand, ctx.camera, {}), p,
                          SourceDouble(n=None, fps=100, name="newcam") if camera else None)

    first = PipelineDouble()
    path = socket_path()
    d = Daemon(SourceDouble(n=None, fps=100), first, [], ctx=ctx, pm=pm, reloader=reloader,
               config=DaemonConfig(control_path=path, stats_interval_s=0))
    with Running(d):
        assert request({"cmd": "reload"}, path=path)["ok"]
        assert first.closed and d.pipeline is pipelines[0]
        ans = request({"cmd": "switch", "profile": "broken"}, path=path)
        assert not ans["ok"] and "fingers.index.lengths_mm.proximal" in ans["error"]
        assert d.pipeline is pipelines[0]  # the broken profile kept the old one
        ans = request({"cmd": "switch", "profile": "default_left", "camera": "webcam_640x480"}, path=path)
        assert ans == {"ok": True, "profile": "default_left", "camera": "webcam_640x480"}
        assert d.source.name == "newcam"
        assert until(lambda: d.status()["source"]["frames"] > 0), d.status()["source"]
        assert not request({"cmd": "switch"}, path=path)["ok"]
    assert calls == [(None, None), ("broken", None), ("default_left", "webcam_640x480")]
    assert loaded == [("default_right", "start"), ("default_right", "reload"), ("default_left", "switch")]


def test_reload_reenables_a_disabled_sink(rt, ctx):
    from test_daemon_doubles import RaisingSink

    from glovedrv.daemon import SinkPolicy

    sink = RaisingSink(fail_first=2, name="flaky")
    d = Daemon(SourceDouble(n=None, fps=100), PipelineDouble(), [sink], ctx=ctx,
               reloader=lambda p, c: Components(ctx, PipelineDouble()),
               config=DaemonConfig(control_path=socket_path(), stats_interval_s=0,
                                   sink_policy=SinkPolicy(max_failures=2, backoff_s=0.01)))
    with Running(d):
        assert until(lambda: d.workers[0].state == "disabled"), d.workers[0].status()
        assert request({"cmd": "reload"}, path=socket_path())["ok"]
        assert until(lambda: d.workers[0].state == "ok" and len(sink.got) > 0), d.workers[0].status()


def test_a_second_daemon_on_the_same_socket_is_refused_and_stale_sockets_are_replaced(rt):
    path = socket_path()
    with ControlServer(path, lambda req: {"ok": True}):
        with pytest.raises(UsageError, match="another glovedrv daemon is running"):
            ControlServer(path, lambda req: {"ok": True}).start()
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(path))  # bound but never listening: a dead daemon's leftover
    stale.close()
    with ControlServer(path, lambda req: {"ok": True, "fresh": True}):
        assert request({"cmd": "status"}, path=path)["fresh"]
    with pytest.raises(ControlUnavailable):
        request({"cmd": "status"}, path=path)


def test_instance_names_are_checked(rt):
    assert socket_path("left").name == "left.sock"
    with pytest.raises(UsageError):
        socket_path("../etc")
