"""The live view in a real browser (headless Chromium via Playwright): the image and the 3D hand update,
and the numbers on the page are the ones the daemon streams (a UDP sink on loopback in the same run).

Needs Debian's ``chromium`` (/usr/bin/chromium) and the ``playwright`` package (the ``test`` extra); Playwright's
own browser downloads are never used. Locally the tests skip with the reason when either is missing; in CI
(``CI=true``) they fail instead.
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path

import numpy as np
import pytest
from test_daemon_doubles import UdpCollector

from glovedrv.daemon import Daemon, DaemonConfig
from glovedrv.hookspecs import ComponentContext
from glovedrv.joints import FINGERS
from glovedrv.plugins import collect, get_plugin_manager
from glovedrv.preview import open_preview
from glovedrv.sinks.udp import UdpSink

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SHOT_DIR = Path(os.environ.get("GLOVEDRV_PREVIEW_SHOTS", "/tmp"))

# JS: a cheap fingerprint of what an element shows (the <img> drawn into a canvas, or a canvas itself)
PIXELS_JS = """(id) => {
  const el = document.getElementById(id);
  let data;
  if (el.tagName === 'IMG') {
    if (!el.naturalWidth) return null;
    const c = document.createElement('canvas'); c.width = 160; c.height = 120;
    const g = c.getContext('2d'); g.drawImage(el, 0, 0, 160, 120); data = g.getImageData(0, 0, 160, 120).data;
  } else {
    data = el.getContext('2d').getImageData(0, 0, el.width, el.height).data;
  }
  let h = 0, lo = 255, hi = 0;
  for (let i = 0; i < data.length; i += 4) { h = (h * 31 + data[i] + 7 * data[i + 1] + 13 * data[i + 2]) >>> 0;
    lo = Math.min(lo, data[i + 1]); hi = Math.max(hi, data[i + 1]); }
  return {hash: h, contrast: hi - lo};
}"""

# JS: the numbers the page shows, read in one go (one consistent update)
SHOWN_JS = """() => {
  const out = {seq: Number(document.getElementById('seq').textContent), angles: {}, fingers: {},
               badge: document.getElementById('hand-badge').textContent,
               fps: Number(document.getElementById('fps').textContent),
               lat50: Number(document.getElementById('lat50').textContent),
               lat99: Number(document.getElementById('lat99').textContent),
               sinks: Array.from(document.querySelectorAll('#sinks tbody tr'))
                        .map(r => Array.from(r.cells).map(c => c.textContent))};
  document.querySelectorAll('#fingers tbody tr').forEach((r) => {
    const f = r.cells[0].textContent;
    out.fingers[f] = {view: r.cells[1].textContent, source: r.cells[2].textContent,
                      confidence: Number(r.cells[3].textContent)};
    out.angles[f] = {};
    for (let k = 4; k < 8; k++) out.angles[f][r.cells[k].dataset.joint] = Number(r.cells[k].textContent);
  });
  return out;
}"""


def _need_browser() -> None:
    reason = None
    if not CHROMIUM.exists():
        reason = f"{CHROMIUM} is missing (Debian: apt-get install chromium)"
    else:
        try:
            import playwright.sync_api  # noqa: F401
        except ImportError:
            reason = "the playwright package is missing (pip install -e '.[test]')"
    if reason:
        if os.environ.get("CI") == "true":
            pytest.fail(f"browser test cannot run in CI: {reason}")
        pytest.skip(reason)


@pytest.fixture(scope="module")
def browser():
    _need_browser()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture()
def page(browser):
    pg = browser.new_page(viewport={"width": 1180, "height": 1000})
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    yield pg
    pg.close()
    assert not errors, f"the page raised: {errors}"


def test_live_view_updates_and_shows_the_streamed_numbers(page, hand, camera):
    from glovedrv.cli.cmd_run import make_pipeline

    registry = collect(get_plugin_manager())
    ctx = ComponentContext(hand, camera, {"loop": True, "realtime": True, "render_process": True})
    with UdpCollector() as col:
        d = Daemon(registry.source("synthetic:demo", ctx), make_pipeline("estimator", ctx, registry),
                   [UdpSink(f"udp://127.0.0.1:{col.port}?format=json")], ctx=ctx,
                   config=DaemonConfig(stats_interval_s=0))
        stack, url = open_preview(d, 0)
        with stack, d:
            loop = threading.Thread(target=d.run, name="test-daemon")
            loop.start()
            try:
                page.goto(url)
                page.wait_for_function("window.glovedrv && window.glovedrv.states >= 10", timeout=60_000)
                # the camera image (MJPEG) and the 3D view change as frames come
                page.wait_for_function(f"({PIXELS_JS})('camera') !== null", timeout=20_000)
                img0 = page.evaluate(PIXELS_JS, "camera")
                view0 = page.evaluate(PIXELS_JS, "hand3d")
                renders0 = page.evaluate("window.glovedrv.view.renders")
                page.wait_for_function(f"h => ({PIXELS_JS})('camera').hash !== h", arg=img0["hash"], timeout=20_000)
                page.wait_for_function(f"h => ({PIXELS_JS})('hand3d').hash !== h", arg=view0["hash"],
                                       timeout=20_000)
                assert page.evaluate("window.glovedrv.view.renders") > renders0
                assert img0["contrast"] > 60 and view0["contrast"] > 60  # a picture, not a blank
                page.wait_for_function("Number(document.getElementById('fps').textContent) > 0", timeout=20_000)
                shown = page.evaluate(SHOWN_JS)
                page.screenshot(path=str(SHOT_DIR / "glovedrv_preview.png"), full_page=True)
            finally:
                d.stop()
                loop.join(10)
        # the server is down with the daemon: the page's event stream notices
        page.wait_for_function("document.getElementById('conn').textContent === 'disconnected'", timeout=10_000)
    sent = {m["seq"]: m for m in (json.loads(b) for _, b in col.packets)}
    assert shown["seq"] in sent, f"frame {shown['seq']} shown on the page was not streamed"
    m = sent[shown["seq"]]
    for f in FINGERS:
        for j, v in m["angles_deg"][f].items():
            assert abs(shown["angles"][f][j] - v) <= 0.05 + 1e-9, (f, j, shown["angles"][f][j], v)
        assert shown["fingers"][f]["source"] == m["fingers"][f]["source"]
        assert abs(shown["fingers"][f]["confidence"] - m["fingers"][f]["confidence"]) <= 0.005 + 1e-9
        assert (shown["fingers"][f]["view"] == "seen") == m["fingers"][f]["visible"]
    assert ("present" in shown["badge"]) == m["hand_present"]
    assert 5 < shown["fps"] < 60 and 0 < shown["lat50"] <= shown["lat99"]
    (name, state, sent_n, _lat), = shown["sinks"]
    assert name == d.workers[0].name and state == "ok" and 0 < int(sent_n) <= len(col.packets)


def test_setup_framing_check_and_colour_picking_by_click(page, hand, camera):
    import cv2

    from glovedrv.preview import PreviewServer
    from glovedrv.preview.setup_view import run_camera_steps
    from glovedrv.setup.wizard import synthetic_setup_frames

    frame = next(iter(synthetic_setup_frames(hand, camera, 1, seed=3)))
    tx, ty = frame.truth["tips_px"]["thumb"]
    said: list[str] = []
    result: dict = {}

    def still():  # the same frame again and again: the click lands where the page shows the thumb marker
        while True:
            yield frame

    with PreviewServer(0) as srv:
        t = threading.Thread(target=lambda: result.setdefault(
            "hand", run_camera_steps(still(), hand, camera, srv.hub, say=said.append, pace_fps=20)))
        t.start()
        try:
            page.goto(srv.url)
            page.wait_for_function("window.glovedrv.mode === 'setup' && "
                                   "document.querySelectorAll('#checks li').length === 4", timeout=20_000)
            checks = page.eval_on_selector_all("#checks li", "ls => ls.map(l => [l.className, l.textContent])")
            assert all(c == "ok" for c, _ in checks), checks  # the synthetic hand is well framed
            page.wait_for_function("document.getElementById('camera').naturalWidth > 0", timeout=20_000)
            page.click("#pick-buttons button[data-finger=thumb]")
            box = page.locator("#camera").bounding_box()
            nw, nh = page.evaluate("[document.getElementById('camera').naturalWidth, "
                                   "document.getElementById('camera').naturalHeight]")
            page.mouse.click(box["x"] + tx * box["width"] / nw, box["y"] + ty * box["height"] / nh)
            page.wait_for_function("document.querySelector('#pick-buttons button[data-finger=thumb]')"
                                   ".classList.contains('picked')", timeout=20_000)
            page.screenshot(path=str(SHOT_DIR / "glovedrv_preview_setup.png"), full_page=True)
            page.click("#done")
            t.join(10)
        finally:
            srv.hub.close()
            t.join(10)
    assert not t.is_alive()
    out = result["hand"]
    picked = out.markers.tips.thumb.color_bgr
    hue = int(cv2.cvtColor(np.uint8([[picked]]), cv2.COLOR_BGR2HSV)[0, 0, 0])
    nominal = int(cv2.cvtColor(np.uint8([[hand.markers.tips.thumb.color_bgr]]), cv2.COLOR_BGR2HSV)[0, 0, 0])
    assert min(abs(hue - nominal), 180 - abs(hue - nominal)) <= 8, (picked, hue, nominal)  # the marker, not skin
    assert out.markers.tips.index == hand.markers.tips.index  # only the clicked finger changed
    assert any(s.startswith("  thumb: marker colour") for s in said)
