"""Switching: the daemon, on the synthetic source streaming to a UDP sink, switches hand and camera profile
live through the control channel -- no gap in the stream, the new profile in effect from the next frame.

The assertions are about order (which frames came before / after each switch answered), never about how
many milliseconds something took: those figures are printed, as they depend on the machine's load."""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest
from test_daemon_doubles import UdpCollector

from glovedrv.daemon import Components, Daemon, DaemonConfig, request, socket_path
from glovedrv.daemon.truth import TruthPipeline
from glovedrv.hookspecs import ComponentContext
from glovedrv.plugins import collect, get_plugin_manager
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.profile.store import ProfileStore
from glovedrv.sinks.protocol import decode

FPS = 30.0


class ProfilePipeline:
    """The ground truth, labelled with the hand profile in effect (as the estimator labels its output);
    records for each processed frame the profile, the frame width and when."""

    def __init__(self, ctx: ComponentContext, seen: list) -> None:
        self.ctx = ctx
        self.seen = seen
        self._truth = TruthPipeline(ctx.hand.hand)

    def process(self, frame):
        self.seen.append((time.monotonic_ns(), self.ctx.hand.name, self.ctx.camera.name, frame.image.shape[1]))
        return dataclasses.replace(self._truth.process(frame), hand=self.ctx.hand.hand)

    def reset(self) -> None:
        pass

    def close(self) -> None:
        pass


@pytest.fixture
def env(tmp_path, monkeypatch):
    monkeypatch.setenv("GLOVEDRV_RUNTIME_DIR", str(tmp_path / "rt"))
    monkeypatch.setenv("GLOVEDRV_HOME", str(tmp_path / "home"))
    cam = load_camera_profile("webcam_640x480")
    i = cam.intrinsics
    half = cam.model_copy(update={"name": "webcam_320x240", "resolution": [320, 240], "intrinsics": i.model_copy(
        update={"fx": i.fx / 2, "fy": i.fy / 2, "cx": (i.cx + 0.5) / 2 - 0.5, "cy": (i.cy + 0.5) / 2 - 0.5})})
    ProfileStore().save(half)
    return tmp_path


def test_switch_hand_and_camera_live_without_a_gap(env):
    registry = collect(get_plugin_manager())
    settings = {"loop": True, "realtime": True}
    seen: list = []
    ctx = ComponentContext(load_hand_profile("default_right"), load_camera_profile("webcam_640x480"), settings)

    def reloader(profile, camera):  # what `glovedrv run` does (cli/cmd_run.py)
        r0 = time.monotonic_ns()
        c = ComponentContext(load_hand_profile(profile or ctx_now[0].hand.name),
                             load_camera_profile(camera or ctx_now[0].camera.name), settings)
        ctx_now[0] = c
        src = registry.source("synthetic:open_to_fist", c) if camera else None
        comps = Components(c, ProfilePipeline(c, seen), src)
        build_ms.append((time.monotonic_ns() - r0) / 1e6)
        return comps

    ctx_now = [ctx]
    build_ms: list[float] = []
    path = socket_path()
    with UdpCollector() as col:
        sink = registry.sink(f"udp://127.0.0.1:{col.port}", ctx)
        d = Daemon(registry.source("synthetic:open_to_fist", ctx), ProfilePipeline(ctx, seen), [sink], ctx=ctx,
                   reloader=reloader, config=DaemonConfig(control_path=path, stats_interval_s=0))
        t = threading.Thread(target=lambda: (d.__enter__(), d.run(), d.__exit__(None, None, None)), daemon=True)
        t.start()
        assert col.wait_for(10, timeout_s=60)
        marks = {}
        for key, req in (("hand", {"cmd": "switch", "profile": "default_left"}),
                         ("camera", {"cmd": "switch", "camera": "webcam_320x240"})):
            assert col.wait_for(len(col.packets) + 5, timeout_s=60)  # streaming before each switch
            t0 = time.monotonic_ns()
            ans = request(req, path=path, timeout_s=60)
            marks[key] = (t0, time.monotonic_ns())
            assert ans["ok"], ans
        assert col.wait_for(len(col.packets) + 8, timeout_s=60)  # and after the last
        dropped = d.status()["source"]["dropped"]
        d.stop("test end")
        t.join(10)
        packets = [(rx, decode(b)) for rx, b in col.packets]
    assert ans == {"ok": True, "profile": "default_left", "camera": "webcam_320x240"}
    period_ns = 1e9 / FPS
    # no gap: every estimate reached the sink (consecutive counters) ...
    counters = [p.counter for _, p in packets]
    assert counters == list(range(len(counters)))
    # ... and no frame was skipped by a switch: the frame numbers run on by one (the new camera's source
    # from 0), except where the latest-frame hand-off dropped frames, which it counts (a loaded machine)
    seqs = [p.seq for _, p in packets]
    steps = np.diff(seqs)
    restart = np.array(seqs[1:]) == 0
    assert int(restart.sum()) == 1, seqs
    assert int((steps[~restart] - 1).sum()) <= dropped, (seqs, dropped)
    rx = np.array([r for r, _ in packets], dtype=np.int64)
    gaps_ms = np.diff(rx) / 1e6
    at_switch = np.zeros(len(gaps_ms), bool)
    for a, b in marks.values():
        at_switch |= (rx[1:] >= a) & (rx[:-1] <= b + period_ns)
    elsewhere = gaps_ms[~at_switch].max()
    h0, h1 = marks["hand"]
    # every frame captured before the request is estimated with the old profile, after the answer with the new
    hands = [(p.timestamp_ns, p.hand) for _, p in packets]
    assert all(h == "right" for ts, h in hands if ts < h0)
    assert all(h == "left" for ts, h in hands if ts >= h1) and any(ts >= h1 for ts, _h in hands)
    # the camera switch: a new source at the new resolution for every frame after the answer
    c0, c1 = marks["camera"]
    after = [s for s in seen if s[0] >= c1]
    assert after and all(s[2] == "webcam_320x240" and s[3] == 320 for s in after)
    assert all(s[3] == 640 for s in seen if s[0] < c0)
    print(f"switch figures: build {max(build_ms):.2f} ms, hand request->applied {(h1 - h0) / 1e6:.1f} ms, "
          f"camera request->applied {(c1 - c0) / 1e6:.1f} ms, first new-camera frame +{(after[0][0] - c1) / 1e6:.1f} "
          f"ms, gap at switches {gaps_ms[at_switch].max():.1f} ms, elsewhere max {elsewhere:.1f} / median "
          f"{np.median(gaps_ms):.1f} ms")
