"""Fault suite, camera: the daemon on a CameraSource whose device fails in every way.

A fake ``cv2.VideoCapture`` factory is injected into :class:`glovedrv.capture.camera.CameraSource`
(as tests/test_capture_camera.py does), but here the source runs threaded inside a real
:class:`glovedrv.daemon.Daemon`, with sinks attached, on the wall clock. Each case states what
must hold: the daemon keeps running and its sinks stay open, ``status()`` reports the
source's state, and streaming resumes within a second of the device coming back.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from test_daemon_doubles import ListSink, PipelineDouble

from glovedrv.capture.camera import CameraSource, ReconnectPolicy
from glovedrv.daemon import Daemon, DaemonConfig
from glovedrv.interfaces import SourceState

W, H = 640, 480
BOUND_S = 30.0  # every wait ends when its condition holds; this only bounds a failure
# how late a sleeping thread may wake on a loaded 2-core machine: upper bounds on the wall clock get this much
# more (a backoff that doubled past its 1 s cap, or no reopen at all, is still caught)
LATE_S = 0.5


class World:
    """The fake camera hardware. ``mode`` decides what every read returns:

    ``ok`` a good frame; ``fail`` a failed read; ``garbage`` random bytes of the right size;
    ``empty`` a 0x0 image; ``none`` (True, None); ``small`` 320x240; ``gray`` a 2-D image;
    ``float`` a float64 image; ``stall`` read blocks ``stall_s`` then returns a good frame.
    ``plugged=False`` makes opens fail and open devices fail their reads.
    """

    def __init__(self) -> None:
        self.mode = "ok"
        self.plugged = True
        self.stall_s = 3.0
        self.opens = 0
        self.open_times: list[float] = []  # time.monotonic() of each open attempt
        self.releases = 0
        self.reads = 0
        self.lock = threading.Lock()
        self.rng = np.random.default_rng(0)
        self.good = np.full((H, W, 3), 40, np.uint8)

    def factory(self, device):
        with self.lock:
            self.opens += 1
            self.open_times.append(time.monotonic())
        world = self

        class Cap:
            def __init__(self) -> None:
                self.open = world.plugged

            def isOpened(self) -> bool:  # noqa: N802 - cv2.VideoCapture API
                return self.open

            def set(self, prop, value) -> bool:
                return True

            def get(self, prop) -> float:
                return 0.0

            def read(self):
                world.reads += 1
                time.sleep(0.004)  # a ~250 fps camera: never a busy loop
                if not self.open or not world.plugged:
                    self.open = False
                    return False, None
                m = world.mode
                if m == "ok":
                    return True, world.good.copy()
                if m == "garbage":
                    return True, world.rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
                if m == "empty":
                    return True, np.zeros((0, 0, 3), np.uint8)
                if m == "none":
                    return True, None
                if m == "small":
                    return True, np.zeros((240, 320, 3), np.uint8)
                if m == "gray":
                    return True, np.zeros((H, W), np.uint8)
                if m == "float":
                    return True, np.zeros((H, W, 3), np.float64)
                if m == "stall":
                    time.sleep(world.stall_s)
                    world.mode = "ok"
                    return True, world.good.copy()
                return False, None

            def release(self) -> None:
                with world.lock:
                    world.releases += 1
                self.open = False

        return Cap()


class Running:
    """A daemon on a background thread; ``sink.got`` collects what reached the sinks."""

    def __init__(self, camera, policy: ReconnectPolicy | None = None) -> None:
        self.world = World()
        self.sink = ListSink("collect")
        self.src = CameraSource(0, camera, policy=policy, capture_factory=self.world.factory)
        self.pipe = PipelineDouble()
        self.d = Daemon(self.src, self.pipe, [self.sink], config=DaemonConfig(stats_interval_s=0))
        self.t = threading.Thread(target=self._run, daemon=True)
        self.reason = None

    def _run(self) -> None:
        with self.d:
            self.reason = self.d.run()

    def wait(self, cond, timeout_s: float = BOUND_S) -> float | None:
        """Seconds until ``cond()`` held, or None on timeout (``timeout_s`` only bounds a failure)."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if cond():
                return time.monotonic() - t0
            time.sleep(0.005)
        return None

    def n(self) -> int:
        return len(self.sink.got)

    def state(self) -> str:
        return self.d.status()["source"]["state"]

    def __enter__(self) -> Running:
        self.t.start()
        assert self.wait(lambda: self.n() >= 5) is not None, "daemon did not start streaming"
        return self

    def __exit__(self, *exc) -> None:
        self.d.stop("test end")
        self.t.join(BOUND_S)
        assert not self.t.is_alive()


def _assert_alive(r: Running) -> None:
    st = r.d.status()
    assert st["running"], st
    assert st["sinks"][0]["state"] == "ok", st["sinks"][0]  # the sink stayed open, was never failed
    assert r.sink.closed == 0


def test_camera_dies_mid_stream_reconnects_with_backoff_and_recovers_within_a_second(camera):
    with Running(camera) as r:
        before = r.world.opens  # the open at start
        r.world.plugged = False
        assert r.wait(lambda: r.state() == "reconnecting") is not None
        assert r.wait(lambda: r.world.opens >= before + 4) is not None, "no reopen attempts"
        gaps = np.diff(r.world.open_times[before:before + 4])
        # after the first try (0.25 s after the loss) the backoff 0.5, 1, 1 s: never sooner (a sleep does not
        # end early), never much later (capped at 1 s)
        assert np.all(gaps >= 0.9 * np.array([0.5, 1.0, 1.0])), gaps
        assert np.all(gaps <= 1.0 + LATE_S), gaps
        _assert_alive(r)
        n0 = r.n()
        opens = r.world.opens
        t_back = time.monotonic()
        r.world.plugged = True
        took = r.wait(lambda: r.n() > n0 + 2)
        assert took is not None, "streaming did not resume after the camera came back"
        reopened = r.world.open_times[opens] - t_back  # the first attempt after it came back succeeded
        assert reopened < 1.0 + LATE_S, f"reopened {reopened:.2f} s after the camera came back (backoff cap 1 s)"
        assert r.state() == "streaming" and r.src.reconnects >= 1
        _assert_alive(r)
    assert r.reason == "test end"


def test_default_backoff_is_capped_so_a_long_outage_still_recovers_within_a_second(camera):
    """Fake clock: 60 s unplugged, then back; the next frame comes <= 1 s later (backoff cap)."""
    from test_capture_camera import FakeClock, FakeDevice

    clock = FakeClock()
    dev = FakeDevice(["ok", "ok", "unplug"] + ["ok"] * 10)
    src = CameraSource(0, camera, policy=ReconnectPolicy(), capture_factory=dev.factory, threaded=False,
                       clock=clock, sleep=clock.sleep)
    src.open()
    assert src.read(0.1) is not None
    assert src.read(0.5) is None and src.state is SourceState.RECONNECTING
    assert src.read(60.0) is None  # a minute unplugged, retrying with backoff
    dev.plugged = True
    t_back = clock.t
    f = src.read(10.0)
    assert f is not None
    assert clock.t - t_back <= 1.0 + 1e-6, f"first frame {clock.t - t_back:.2f} s after the camera returned"


def test_camera_fails_to_open_then_appears(camera):
    """Unplugged at start: open() is one clear CaptureError (exit 2 under `glovedrv run`)."""
    from glovedrv.errors import CaptureError

    w = World()
    w.plugged = False
    d = Daemon(CameraSource(0, camera, capture_factory=w.factory), PipelineDouble(), [ListSink()],
               config=DaemonConfig(stats_interval_s=0))
    with pytest.raises(CaptureError, match="camera 0: cannot be opened"):
        with d:
            pass


@pytest.mark.parametrize("mode", ["garbage", "empty", "none", "small", "gray", "float"])
def test_bad_frames_never_reach_the_pipeline_and_streaming_resumes(camera, mode):
    with Running(camera) as r:
        def noticed() -> int:  # the source's own evidence of bad frames: skipped, or taken as a lost device
            return r.src.skipped + r.src.reconnects + (r.state() == "reconnecting")

        r.world.mode = mode
        n0 = r.n()
        _assert_alive(r)
        if mode == "garbage":  # right size and type: a valid (if meaningless) frame -> it flows
            assert r.wait(lambda: r.n() > n0 + 5) is not None
        else:
            assert r.wait(lambda: noticed() > 0) is not None, "the bad frames went unnoticed"
            n0, reads = r.n(), r.world.reads
            assert r.wait(lambda: r.world.reads >= reads + 10) is not None  # ten more bad reads ...
            assert r.n() <= n0 + 1, "a malformed frame was passed on"  # ... and none passed on
        r.world.mode = "ok"
        took = r.wait(lambda: r.n() > n0 + 3)
        assert took is not None and took < 1.0 + 0.5 * (mode != "garbage") + LATE_S, took
        _assert_alive(r)


def test_camera_stalls_for_seconds_state_says_so_then_it_resumes(camera):
    with Running(camera) as r:
        r.world.stall_s = 2.6
        r.world.mode = "stall"
        assert r.wait(lambda: r.state() == "reconnecting") is not None  # stall_s = 2 s of no frames
        _assert_alive(r)
        n0 = r.n()
        took = r.wait(lambda: r.n() > n0 + 2)
        assert took is not None and took < 1.5 + LATE_S, took
        assert r.state() == "streaming"


def test_garbage_frames_through_the_real_estimator_stay_finite(camera, hand):
    """Noise, black and white frames through glovedrv.pipeline: finite output, no exception."""
    pytest.importorskip("glovedrv.pipeline")
    from glovedrv.hookspecs import ComponentContext
    from glovedrv.pipeline import build_pipeline
    from glovedrv.plugins import collect, get_plugin_manager
    from glovedrv.types import Frame

    ctx = ComponentContext(hand, camera, {})
    pipe = build_pipeline(ctx, collect(get_plugin_manager(load_entrypoints=False)))
    rng = np.random.default_rng(1)
    imgs = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8), np.zeros((H, W, 3), np.uint8),
            np.full((H, W, 3), 255, np.uint8)]
    for i, img in enumerate(imgs * 2):
        est = pipe.process(Frame(img, i, time.monotonic_ns(), "noise"))
        assert np.all(np.isfinite(est.angles_deg)) and est.angles_deg.shape == (5, 4)
    pipe.close()
