"""OSC sink: bundles with timetags to a python-osc server, address scheme, VRChat map, rate cap."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_server import ThreadingOSCUDPServer
from test_daemon_doubles import UdpCollector

from glovedrv.errors import SinkError
from glovedrv.joints import FINGERS, JOINTS
from glovedrv.pose import WristPose
from glovedrv.sinks.osc import OscSink, capture_wallclock_s, curl_splay
from glovedrv.types import Estimate, FingerState


def est(seq=1, hand="left", curl=0.5, abd=10.0, wrist=True):
    a = np.zeros((5, 4))
    a[1:, 0], a[1:, 2], a[1:, 3] = 90 * curl, 100 * curl, 80 * curl
    a[0, 0], a[0, 2], a[0, 3] = 90 * curl, 60 * curl, 80 * curl
    a[1:, 1] = abd
    a[0, 1] = 45.0
    fingers = {f: FingerState(f != "thumb", "ik" if f != "thumb" else "aspect_table", 0.75) for f in FINGERS}
    w = WristPose((1.0, 2.0, 300.0), (3.0, 4.0, 5.0)) if wrist else None
    return Estimate(seq, time.monotonic_ns() - 2_000_000, hand, a, w, fingers)


class OscReceiver:
    """A python-osc server on an ephemeral loopback port collecting (address, args)."""

    def __init__(self) -> None:
        self.got: list[tuple[str, tuple]] = []
        d = Dispatcher()
        d.set_default_handler(lambda addr, *args: self.got.append((addr, args)))
        self.server = ThreadingOSCUDPServer(("127.0.0.1", 0), d)
        self.port = self.server.server_address[1]
        self._t = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)

    def values(self) -> dict[str, tuple]:
        return dict(self.got)

    def wait_for(self, addr: str, timeout_s: float = 30.0) -> bool:
        """True once a message to ``addr`` has arrived; ``timeout_s`` only bounds a failure."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if any(a == addr for a, _ in self.got):
                return True
            time.sleep(0.01)
        return False

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc):
        self.server.shutdown()
        self.server.server_close()


def test_python_osc_server_receives_glovedrv_and_vrchat_addresses():
    e = est()
    with OscReceiver() as rx, OscSink(f"osc://127.0.0.1:{rx.port}?rate=0") as sink:
        sink.send(e)
        for addr in ("/avatar/parameters/LeftLittleSplay", "/glovedrv/wrist/position_mm", "/glovedrv/seq",
                     "/glovedrv/thumb/source", "/glovedrv/little/dip"):  # one bundle, dispatched message by message
            assert rx.wait_for(addr), addr
    v = rx.values()
    for i, f in enumerate(FINGERS):
        for k, j in enumerate(JOINTS[f]):
            (val,) = v[f"/glovedrv/{f}/{j}"]
            assert isinstance(val, float) and val == pytest.approx(e.angles_deg[i, k], abs=1e-4)
    assert v["/glovedrv/index/visible"] == (True,) and v["/glovedrv/thumb/visible"] == (False,)
    assert v["/glovedrv/thumb/source"] == ("aspect_table",)
    assert v["/glovedrv/seq"] == (1,) and v["/glovedrv/hand"] == ("left",)
    assert v["/glovedrv/wrist/position_mm"] == pytest.approx((1.0, 2.0, 300.0))
    (curl,) = v["/avatar/parameters/LeftIndexCurl"]
    assert isinstance(curl, float) and curl == pytest.approx(0.5, abs=1e-6)
    assert v["/avatar/parameters/LeftIndexSplay"][0] == pytest.approx(0.4, abs=1e-6)
    assert v["/avatar/parameters/LeftThumbSplay"][0] == pytest.approx(0.5, abs=1e-6)  # cm_radial 45 of 0..60
    assert not any(a.startswith("/avatar/parameters/Right") for a in v)


def test_one_bundle_per_frame_with_the_capture_time_as_timetag():
    e = est()
    with UdpCollector() as col, OscSink(f"osc://127.0.0.1:{col.port}?rate=0&map=vrchat") as sink:
        mono_ns, t_wall = time.monotonic_ns(), time.time()  # one instant on both clocks
        sink.send(e)
        sink.send(est(seq=2))
        assert col.wait_for(2)
    assert len(col.packets) == 2
    b = OscBundle(col.packets[0][1])
    assert b.num_contents == 11  # curl + splay per finger, hand present
    # the capture time on the wall clock, however long ago the estimate was made (a loaded machine)
    assert b.timestamp == pytest.approx(t_wall - (mono_ns - e.timestamp_ns) / 1e9, abs=0.05)


def test_map_and_prefix_options():
    with UdpCollector() as col, OscSink(f"osc://127.0.0.1:{col.port}?rate=0&map=glovedrv&prefix=/glove/right") as s:
        s.send(est(wrist=False))
        assert col.wait_for(1)
    addrs = [m.address for m in OscBundle(col.packets[0][1])]
    assert "/glove/right/index/pip" in addrs and not any(a.startswith("/avatar") for a in addrs)
    assert not any("wrist" in a for a in addrs)  # no marker, no wrist messages
    for bad in ["osc://h:1?map=all", "osc://h:1?rate=-1", "osc://h:1?rate=fast", "osc://h:1?prefix=nope"]:
        with pytest.raises(SinkError):
            OscSink(bad)


def test_rate_cap_skips_frames_between_bundles():
    """The cap runs on the frames' capture times: 200 estimates/s of capture time for 0.5 s, offered as
    fast as the machine goes (a loaded machine changes nothing)."""
    from dataclasses import replace

    n = 100
    t0 = time.monotonic_ns() - 600_000_000
    with UdpCollector() as col, OscSink(f"osc://127.0.0.1:{col.port}?rate=20&map=vrchat") as sink:
        for i in range(n):
            sink.send(replace(est(seq=i), timestamp_ns=t0 + i * 5_000_000))
        assert col.wait_for(sink.sent)
    assert 8 <= len(col.packets) <= 12, len(col.packets)  # 20 Hz for 0.5 s
    assert sink.skipped == n - sink.sent


def test_curl_and_splay_ranges():
    open_, fist = est(curl=0.0, abd=-25.0), est(curl=1.0, abd=25.0)
    c0, s0 = curl_splay(open_.angles_deg)
    c1, s1 = curl_splay(fist.angles_deg)
    assert np.allclose(c0, 0) and np.allclose(c1, 1)
    assert np.allclose(s0[1:], -1) and np.allclose(s1[1:], 1)
    c, _ = curl_splay(np.full((5, 4), 500.0))
    assert np.all(c <= 1.0)


def test_implausible_timestamps_are_sent_immediately():
    assert capture_wallclock_s(0, now_mono_ns=10**15, now_wall_s=1.7e9) == 0  # IMMEDIATELY
    assert capture_wallclock_s(10**9, now_mono_ns=2 * 10**9, now_wall_s=100.0) == pytest.approx(99.0)


def _jittered_frames(fps: float, n: int, sigma_ms: float, seed: int = 3) -> list[int]:
    rng = np.random.default_rng(seed)
    jitter = np.clip(rng.normal(0.0, sigma_ms, n), -2.5 * sigma_ms, 2.5 * sigma_ms)
    return [10**12 + int((k / fps + j / 1000.0) * 1e9) for k, j in enumerate(jitter)]  # a monotonic clock


def test_rate_30_passes_every_frame_of_a_jittery_30fps_camera():
    from glovedrv.sinks import RateLimiter

    for seed in range(5):  # capture times jittering by up to +-7.5 ms (a quarter period)
        lim = RateLimiter(30.0)
        frames = _jittered_frames(30.0, 900, sigma_ms=3.0, seed=seed)
        assert sum(lim.allow(t) for t in frames) == len(frames)
    # and it still caps: a 60 fps camera gets 30 bundles a second, a 200 fps one too
    for fps in (60.0, 200.0):
        lim = RateLimiter(30.0)
        frames = _jittered_frames(fps, int(fps * 10), sigma_ms=1.0)
        assert abs(sum(lim.allow(t) for t in frames) - 300) <= 2
    # after a pause the schedule restarts: no burst of catch-up bundles
    lim = RateLimiter(30.0)
    assert lim.allow(0) and lim.allow(5 * 10**9)
    assert not lim.allow(5 * 10**9 + 5_000_000)


def test_rate_skipped_estimates_are_not_reported_as_sent():
    with UdpCollector() as col, OscSink(f"osc://127.0.0.1:{col.port}?rate=1&map=vrchat") as sink:
        results = [sink.send(est(seq=k)) for k in range(5)]  # five capture times within 1 s
    assert results == [True, False, False, False, False]
    assert (sink.sent, sink.skipped) == (1, 4)


def test_a_vrchat_target_gets_only_avatar_parameters_by_default():
    assert OscSink("osc://127.0.0.1:9000").map == "vrchat"
    assert OscSink("osc://127.0.0.1").map == "vrchat"  # 9000 is the default port
    assert OscSink("osc://127.0.0.1:9500?profile=vrchat").map == "vrchat"
    assert OscSink("osc://127.0.0.1:9500").map == "both"
    assert OscSink("osc://127.0.0.1:9000?map=both").map == "both"
    with UdpCollector() as col, OscSink(f"osc://127.0.0.1:{col.port}?profile=vrchat&rate=0") as sink:
        sink.send(est())
        assert col.wait_for(1)
    addrs = [m.address for m in OscBundle(col.packets[0][1])]
    assert addrs and all(a.startswith("/avatar/parameters/") for a in addrs), addrs
    with pytest.raises(SinkError, match="profile"):
        OscSink("osc://h:1?profile=unity")


@pytest.mark.parametrize(("names", "hand", "expect"), [
    ("vrchat", "right", ["RightThumbCurl", "RightLittleSplay", "RightHandPresent"]),
    ("vrchat", "left", ["LeftIndexCurl", "LeftLittleCurl", "LeftHandPresent"]),
    ("opengloves", "right", ["rightThumbCurl", "rightPinkySplay", "rightHandPresent"]),
    ("opengloves", "left", ["leftIndexSplay", "leftPinkyCurl", "leftHandPresent"]),
])
def test_avatar_parameter_name_styles(names, hand, expect):
    with OscReceiver() as rx, OscSink(f"osc://127.0.0.1:{rx.port}?map=vrchat&rate=0&names={names}") as sink:
        sink.send(est(hand=hand))
        assert rx.wait_for(f"/avatar/parameters/{expect[-1]}")
    got = rx.values()
    for n in expect:
        assert f"/avatar/parameters/{n}" in got, sorted(got)
    assert len(got) == 11
    with pytest.raises(SinkError, match="names"):
        OscSink("osc://h:1?names=unity")


def test_hand_lost_and_back_pass_the_rate_cap_at_once():
    from dataclasses import replace

    with OscReceiver() as rx, OscSink(f"osc://127.0.0.1:{rx.port}?map=both&rate=1") as sink:
        assert sink.send(est(seq=1, hand="right"))
        assert sink.send(replace(est(seq=2, hand="right"), hand_present=False))  # lost: sent although rate-capped
        assert not sink.send(replace(est(seq=3, hand="right"), hand_present=False))
        assert sink.send(est(seq=4, hand="right"))  # back
        end = time.monotonic() + 30.0  # a failure bound only
        while sum(a == "/avatar/parameters/RightHandPresent" for a, _ in rx.got) < 3 and time.monotonic() < end:
            time.sleep(0.01)
    seen = [args[0] for a, args in rx.got if a == "/avatar/parameters/RightHandPresent"]
    assert seen == [True, False, True]
    assert [args[0] for a, args in rx.got if a == "/glovedrv/hand_present"] == [True, False, True]


def test_two_hands_in_one_stream_each_get_the_rate():
    from dataclasses import replace

    with UdpCollector() as col, OscSink(f"osc://127.0.0.1:{col.port}?map=vrchat&rate=30") as sink:
        t0 = 10**12
        n = 0
        for k in range(60):  # 2 s of a 30 fps camera seeing both hands: left and right 1 ms apart
            for hand, dt in (("right", 0), ("left", 1_000_000)):
                n += sink.send(replace(est(seq=k, hand=hand), timestamp_ns=t0 + k * 33_333_333 + dt))
    assert n == 120 and sink.skipped == 0
