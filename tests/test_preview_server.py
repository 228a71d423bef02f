"""The live view's server and hub without a browser: routes, loopback-only Host check, clicks, and no cost unwatched."""

from __future__ import annotations

import http.client
import json
import socket
import threading

import numpy as np
import pytest
from test_daemon_doubles import PipelineDouble, SourceDouble

from glovedrv.daemon import Daemon, DaemonConfig
from glovedrv.errors import GlovedrvError
from glovedrv.hookspecs import ComponentContext
from glovedrv.preview import Click, PreviewServer, open_preview
from glovedrv.preview.hub import finite_json
from glovedrv.preview.server import BOUNDARY, parse_click, parse_port


def _get(port, path, host=None, method="GET", body=None, headers=None):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    h = {"Host": host or f"127.0.0.1:{port}", **(headers or {})}
    c.request(method, path, body=body, headers=h)
    r = c.getresponse()
    return r.status, r.getheader("Content-Type"), r.read()


def test_page_and_assets_are_served_from_the_package_and_other_hosts_are_refused():
    with PreviewServer(0) as srv:
        st, ctype, body = _get(srv.port, "/")
        assert st == 200 and ctype.startswith("text/html") and b"/static/app.js" in body
        for name in ("app.js", "hand3d.js", "plots.js", "style.css"):
            st, _, body = _get(srv.port, f"/static/{name}")
            assert st == 200 and len(body) > 200
        assert b"http" not in _get(srv.port, "/static/app.js")[2].replace(b"/click", b"")  # no outside URL
        assert _get(srv.port, "/static/../server.py")[0] == 404
        assert _get(srv.port, "/nothing")[0] == 404
        assert _get(srv.port, "/", host="evil.example:80")[0] == 403  # DNS rebinding: refused
        assert srv.url == f"http://127.0.0.1:{srv.port}/"
    assert PreviewServer().host == "127.0.0.1" and PreviewServer().port == 8765  # loopback and the documented port
    from glovedrv.cli.cmd_run import DEFAULT_PREVIEW_PORT

    assert DEFAULT_PREVIEW_PORT == 8765  # the CLI's copy (it does not import the server)


def test_a_busy_port_is_one_clear_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(GlovedrvError, match=r"cannot listen on 127\.0\.0\.1:\d+.*--preview PORT"):
            PreviewServer(s.getsockname()[1]).__enter__()
    with pytest.raises(GlovedrvError, match="0..65535"):
        parse_port("99999")
    assert parse_port("0") == 0


def test_clicks_are_validated_and_delivered_in_order():
    with PreviewServer(0) as srv:
        hdr = {"Content-Type": "application/json"}
        assert _get(srv.port, "/click", method="POST", body=b'{"x": 10.5, "y": 20, "finger": "ring"}',
                    headers=hdr)[0] == 200
        assert _get(srv.port, "/click", method="POST", body=b'{"action": "done"}', headers=hdr)[0] == 200
        st, _, body = _get(srv.port, "/click", method="POST", body=b'{"x": -1, "y": 2}', headers=hdr)
        assert st == 400 and b"x:" in body
        assert _get(srv.port, "/click", method="POST", body=b'{"x": 1, "y": 2}',
                    headers={"Content-Type": "text/plain"})[0] == 415  # a cross-site form cannot post JSON
        assert srv.hub.wait_click(1) == Click(10.5, 20.0, "ring", "click")
        assert srv.hub.wait_click(1).action == "done"
        assert srv.hub.wait_click(0.01) is None
    for bad, key in ((b"[1]", "object"), (b'{"x": 1, "y": "a"}', "y:"), (b'{"x": 1, "y": 1, "finger": "toe"}',
                                                                           "finger"), (b"nope", "JSON")):
        with pytest.raises(ValueError, match=key):
            parse_click(bad)


def test_state_json_is_finite():
    assert json.loads(finite_json({"a": [1.0, float("nan")], "b": {"c": float("inf")}})) == \
        {"a": [1.0, None], "b": {"c": None}}


def _read_mjpeg_frames(port, n, got, ready):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    c.request("GET", "/stream.mjpg", headers={"Host": f"127.0.0.1:{port}"})
    r = c.getresponse()
    assert r.getheader("Content-Type") == f"multipart/x-mixed-replace; boundary={BOUNDARY}"
    ready.set()
    while len(got) < n:
        line = r.fp.readline()
        if line.lower().startswith(b"content-length:"):
            r.fp.readline()
            got.append(r.fp.read(int(line.split(b":")[1])))
    c.close()


def test_nothing_is_built_without_a_page_and_images_only_for_an_image_stream(hand, camera):
    """No page: the observer returns at once. An event stream only: states, no JPEGs. The MJPEG stream: JPEGs."""
    d = Daemon(SourceDouble(n=None, fps=100, size=(160, 120)), PipelineDouble(), [],
               ctx=ComponentContext(hand, camera, {}), config=DaemonConfig(stats_interval_s=0))
    stack, url = open_preview(d, 0)
    hub = d.observers[0].hub
    live = d.observers[0]
    port = int(url.rsplit(":", 1)[1].strip("/"))
    twenty = threading.Event()
    d.add_observer(lambda daemon, _item, _est: daemon.processed >= 20 and twenty.set())
    with stack, d:
        t = threading.Thread(target=d.run)
        t.start()
        assert twenty.wait(10)
        assert hub.images_encoded == hub.states_built == live.handed == 0
        # an event stream: states follow the frames; still no JPEG
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        c.request("GET", "/events", headers={"Host": f"127.0.0.1:{port}"})
        r = c.getresponse()
        assert r.getheader("Content-Type") == "text/event-stream"
        states = []
        while len(states) < 5:
            line = r.fp.readline()
            if line.startswith(b"data: "):
                states.append(json.loads(line[6:]))
        assert hub.images_encoded == 0 and hub.states_built >= 5
        s = states[-1]
        assert s["mode"] == "daemon" and s["estimate"]["seq"] > states[0]["estimate"]["seq"]
        assert np.asarray(s["estimate"]["joints_mm"]).shape == (5, 4, 3)
        assert s["model"]["side"] == "right" and s["stats"]["estimates"] > 0
        # an image stream: JPEGs
        got: list[bytes] = []
        ready = threading.Event()
        _read_mjpeg_frames(port, 3, got, ready)
        assert all(g[:2] == b"\xff\xd8" and g[-2:] == b"\xff\xd9" for g in got)  # whole JPEGs
        assert hub.images_encoded >= 3
        c.close()
        d.stop()
        t.join(5)
    assert hub.closed and not t.is_alive()


def test_cli_port_errors_are_one_line_exit_2(capsys):
    from glovedrv.cli.main import main

    with pytest.raises(SystemExit) as e:
        main(["run", "--preview", "70000"])
    assert e.value.code == 2 and "0..65535" in capsys.readouterr().err
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        rc = main(["preview", str(s.getsockname()[1]), "--source", "synthetic", "--pipeline", "truth",
                   "--frames", "1", "--no-control", "--render-in-process"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("glovedrv preview: live view: cannot listen on 127.0.0.1:")


def test_a_frame_that_comes_while_the_preview_is_busy_is_skipped(hand, camera, monkeypatch):
    from glovedrv.daemon.capture import CapturedFrame
    from glovedrv.preview import DaemonPreview, PreviewHub

    started, release = threading.Event(), threading.Event()
    monkeypatch.setattr(DaemonPreview, "publish", lambda self, it: (started.set(), release.wait(5)))
    hub = PreviewHub()
    d = Daemon(SourceDouble(n=1), PipelineDouble(), [], ctx=ComponentContext(hand, camera, {}))
    with hub.watching("state"), DaemonPreview(hub) as live:
        est = PipelineDouble().process(_frame(0))
        live(d, CapturedFrame(_frame(0), 0, 0, 0.0), est)
        assert started.wait(5)
        live(d, CapturedFrame(_frame(1), 0, 0, 0.0), est)  # the worker is busy: skipped, not queued
        assert live.skipped == 1 and live.handed == 1 and len(live.slot) == 0
        release.set()


def _frame(seq):
    from glovedrv.types import Frame

    return Frame(np.zeros((48, 64, 3), np.uint8), seq, seq * 1000, "test", truth={"angles": np.zeros((5, 4))})
