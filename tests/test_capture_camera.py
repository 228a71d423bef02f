"""CameraSource: reopen with backoff, state reporting, bad frames -- driven by a fake device."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from glovedrv.capture.camera import CameraSource, ReconnectPolicy, parse_device
from glovedrv.errors import CaptureError
from glovedrv.interfaces import CaptureSource, SourceState


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += max(dt, 1e-3)


class FakeDevice:
    """A scripted world: ``plugged`` decides whether opens succeed; ``script`` yields per read
    "ok" (a good frame), "fail" (read error), "small" (a frame of the wrong size)."""

    def __init__(self, script: list[str], size=(640, 480)) -> None:
        self.script = list(script)
        self.plugged = True
        self.opens = 0
        self.releases = 0
        self.size = size
        self.props: dict[int, float] = {}

    def factory(self, device):
        self.opens += 1
        dev = self

        class Cap:
            def __init__(self) -> None:
                self.open = dev.plugged

            def isOpened(self) -> bool:  # noqa: N802 - cv2.VideoCapture API
                return self.open

            def set(self, prop, value) -> bool:
                dev.props[prop] = value
                return True

            def get(self, prop) -> float:
                return dev.props.get(prop, 0.0)

            def read(self):
                if not self.open or not dev.script:
                    return False, None
                what = dev.script.pop(0)
                if what == "ok":
                    return True, np.full((dev.size[1], dev.size[0], 3), 7, np.uint8)
                if what == "small":
                    return True, np.zeros((240, 320, 3), np.uint8)
                if what == "unplug":
                    dev.plugged = False
                    self.open = False
                    return False, None
                return False, None

            def release(self) -> None:
                dev.releases += 1
                self.open = False

        return Cap()


def make(camera, dev: FakeDevice, clock: FakeClock, **policy) -> CameraSource:
    pol = ReconnectPolicy(**{"fail_reads": 2, "backoff_initial_s": 0.5, "backoff_max_s": 2.0, **policy})
    return CameraSource(0, camera, policy=pol, capture_factory=dev.factory, threaded=False, clock=clock,
                        sleep=clock.sleep)


def test_fails_recovers_and_reports_state(camera):
    clock = FakeClock()
    dev = FakeDevice(["ok", "ok", "ok", "unplug", "fail"] + ["ok"] * 5)
    src = make(camera, dev, clock)
    assert isinstance(src, CaptureSource)
    src.open()  # consumes the first "ok" to check the size
    assert src.state is SourceState.STREAMING
    assert dev.props  # resolution / fps requested from the camera profile
    f0 = src.read(0.1)
    f1 = src.read(0.1)
    assert (f0.seq, f1.seq) == (0, 1) and f0.source == "camera:0"
    # the device vanishes: read returns None (never raises) and the state says so
    assert src.read(0.1) is None  # retried within the timeout: 2 failed reads = lost
    assert src.state is SourceState.RECONNECTING and "failed reads" in src.last_error
    # reopen attempts while unplugged back off exponentially: 0.5, 1.0, 2.0, 2.0 s
    opens_before = dev.opens
    t_start = clock.t
    assert src.read(5.0) is None  # keeps trying within the timeout, returns None
    assert src.state is SourceState.RECONNECTING
    attempts = dev.opens - opens_before
    assert 2 <= attempts <= 5, attempts
    assert clock.t - t_start >= 5.0
    # plugged back in: the next due attempt reopens and frames flow with increasing seq
    dev.plugged = True
    f = src.read(5.0)
    assert f is not None and f.seq == 2
    assert src.state is SourceState.STREAMING and src.reconnects == 1
    assert src.read(0.1).seq == 3
    src.close()
    assert src.state is SourceState.CLOSED and dev.releases >= 2


def test_gives_up_after_max_attempts(camera):
    clock = FakeClock()
    dev = FakeDevice(["ok", "unplug"])
    src = make(camera, dev, clock, fail_reads=1, max_reopen_attempts=3)
    src.open()
    assert src.read(0.1) is None
    assert src.state is SourceState.RECONNECTING
    assert src.read(60.0) is None
    assert src.state is SourceState.FAILED and "3 reopen attempts" in src.last_error
    assert src.read(1.0) is None  # still no exception


def test_bad_frames_are_skipped_and_counted(camera):
    clock = FakeClock()
    dev = FakeDevice(["ok", "small", "small", "ok"])
    src = make(camera, dev, clock)
    src.open()
    f = src.read(1.0)
    assert f is not None and f.seq == 0 and src.skipped == 2


@pytest.mark.parametrize("script,match", [([], "delivers no frames"), (["small"], "320x240")])
def test_open_errors_are_capture_errors(camera, script, match):
    dev = FakeDevice(script)
    with pytest.raises(CaptureError, match=match):
        make(camera, dev, FakeClock()).open()


def test_unopenable_and_missing_devices(camera, tmp_path):
    dev = FakeDevice(["ok"])
    dev.plugged = False
    with pytest.raises(CaptureError, match="cannot be opened"):
        make(camera, dev, FakeClock()).open()
    src = CameraSource(str(tmp_path / "video9"), camera, capture_factory=dev.factory)
    src.device = "/dev/glovedrv-no-such-video9"
    with pytest.raises(CaptureError, match="no such device"):
        src.open()


def test_factory_exception_is_a_failed_attempt(camera):
    def boom(device):
        raise RuntimeError("backend exploded")

    with pytest.raises(CaptureError, match="cannot be opened"):
        CameraSource(0, camera, capture_factory=boom, threaded=False).open()


def test_threaded_keeps_newest_frame_and_recovers(camera):
    dev = FakeDevice(["ok"] * 3 + ["unplug"])
    lock = threading.Lock()

    def factory(device):
        with lock:
            cap = dev.factory(device)
        return cap

    pol = ReconnectPolicy(fail_reads=1, backoff_initial_s=0.01, backoff_max_s=0.02)
    with CameraSource(1, camera, policy=pol, capture_factory=factory) as src:
        got = [src.read(1.0)]
        deadline = time.monotonic() + 2.0
        while src.state is not SourceState.RECONNECTING and time.monotonic() < deadline:
            time.sleep(0.005)
        assert src.state is SourceState.RECONNECTING
        dev.script += ["ok"] * 1000
        dev.plugged = True
        f = src.read(2.0)
        while f is not None and f.seq < 5:
            f = src.read(2.0)
        assert f is not None and f.seq >= 5
        assert src.reconnects >= 1 and src.state is SourceState.STREAMING
        assert got[0] is not None
    assert src.state is SourceState.CLOSED


def test_parse_device():
    assert parse_device("0") == 0 and parse_device(None) == 0 and parse_device(2) == 2
    assert parse_device("/dev/video2") == "/dev/video2"


@pytest.mark.hardware
def test_real_camera_if_present(camera):
    import glob

    devices = sorted(glob.glob("/dev/video*"))
    if not devices:
        pytest.skip("no camera: no /dev/video* device on this machine")
    try:
        src = CameraSource(devices[0], camera)
        src.open()
    except CaptureError as e:  # e.g. a metadata node or another resolution: the message must say which
        assert devices[0] in str(e)
        pytest.skip(f"{devices[0]} cannot stream {camera.width}x{camera.height}: {e}")
    try:
        f = src.read(3.0)
        assert f is not None and f.image.shape == (camera.height, camera.width, 3)
    finally:
        src.close()
