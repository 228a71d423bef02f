"""Switching: the daemon, on the synthetic source streaming to a UDP sink, switches hand and camera
profile live through the control channel -- no gap in the stream, the new profile in effect at once."""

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
        assert col.wait_for(10, timeout_s=10)
        marks = {}
        for key, req in (("hand", {"cmd": "switch", "profile": "default_left"}),
                         ("camera", {"cmd": "switch", "camera": "webcam_320x240"})):
            time.sleep(0.3)
            t0 = time.monotonic_ns()
            ans = request(req, path=path)
            marks[key] = (t0, time.monotonic_ns())
            assert ans["ok"], ans
        time.sleep(0.4)
        d.stop("test end")
        t.join(5)
        packets = [(rx, decode(b)) for rx, b in col.packets]
    assert ans == {"ok": True, "profile": "default_left", "camera": "webcam_320x240"}
    period_ns = 1e9 / FPS
    # no gap: every estimate reached the sink (consecutive counters) ...
    counters = [p.counter for _, p in packets]
    assert counters == list(range(len(counters)))
    # ... no frame was skipped by a switch (frame numbers run on by one; the new camera's source from 0) ...
    seqs = [p.seq for _, p in packets]
    steps = np.diff(seqs)
    assert np.all((steps == 1) | (np.array(seqs[1:]) == 0)) and list(np.array(seqs[1:])[steps != 1]) == [0], seqs
    # ... and the stream did not stall at a switch: the arrival gap spanning each switch is no longer
    # than 2.5 frame periods (or, on a machine too loaded for that, than 1.5 x the longest gap elsewhere)
    rx = np.array([r for r, _ in packets], dtype=np.int64)
    gaps_ms = np.diff(rx) / 1e6
    at_switch = np.zeros(len(gaps_ms), bool)
    for a, b in marks.values():
        at_switch |= (rx[1:] >= a) & (rx[:-1] <= b + period_ns)
    elsewhere = gaps_ms[~at_switch].max()
    assert gaps_ms[at_switch].max() < max(2.5 * period_ns / 1e6, 1.5 * elsewhere), \
        f"gap at a switch {gaps_ms[at_switch].max():.1f} ms (elsewhere at most {elsewhere:.1f} ms)"
    # building the new profile's components takes well under a frame period; the request waits at
    # most for the frame being processed (the switch runs between frames), so reply within ~2 periods
    assert max(build_ms) < period_ns / 1e6, build_ms
    h0, h1 = marks["hand"]
    assert (h1 - h0) < 2 * period_ns + 30e6, f"hand switch took {(h1 - h0) / 1e6:.1f} ms"
    # ... and every frame captured after it is estimated with (and labelled by) the new profile
    hands = [(p.timestamp_ns, p.hand) for _, p in packets]
    assert all(h == "right" for ts, h in hands if ts < h0)
    assert all(h == "left" for ts, h in hands if ts >= h1)
    first_left = min(r for r, p in packets if p.hand == "left")
    assert first_left - h1 < period_ns + 30e6  # the next frame already has it
    # the camera switch: a new source at the new resolution, first frame within one period
    c0, c1 = marks["camera"]
    assert (c1 - c0) < 2 * period_ns + 50e6, f"camera switch took {(c1 - c0) / 1e6:.1f} ms"
    after = [s for s in seen if s[0] >= c1]
    assert after and all(s[2] == "webcam_320x240" and s[3] == 320 for s in after)
    assert after[0][0] - c1 < period_ns + 30e6
    assert all(s[3] == 640 for s in seen if s[0] < c0)
    print(f"switch figures: build {max(build_ms):.2f} ms, hand request->applied {(h1 - h0) / 1e6:.1f} ms, "
          f"camera request->applied {(c1 - c0) / 1e6:.1f} ms, first new-camera frame +{(after[0][0] - c1) / 1e6:.1f} "
          f"ms, gap at switches {gaps_ms[at_switch].max():.1f} ms, elsewhere max {elsewhere:.1f} / median "
          f"{np.median(gaps_ms):.1f} ms")
