"""Capture source: a real camera through OpenCV (``camera:INDEX`` or ``camera:/dev/videoN``).

Resolution and fps are requested from the camera profile. ``open`` raises
:class:`~glovedrv.errors.CaptureError` when the device does not exist, cannot be opened, or
delivers frames of another size than the profile's. After that the source never raises into
the caller: when reads fail (unplugged, driver error) or frames stop, it releases the device
and reopens it with exponential backoff, reporting ``SourceState.RECONNECTING`` meanwhile
(``FAILED`` only after ``max_reopen_attempts``, if set). Bad frames are skipped and counted.

A worker thread owns the device and keeps only the newest frame (a slow consumer drops stale
frames instead of queueing latency); ``threaded=False`` runs the same state machine inside
``read`` -- the tests drive it that way with a fake device and a fake clock.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2

from glovedrv.capture.devices import default_factory, opencv_quiet
from glovedrv.capture.devices import parse_camera_spec as parse_device
from glovedrv.capture.images import frame_problem
from glovedrv.errors import CaptureError
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.interfaces import SourceState
from glovedrv.profile.models import CameraProfile
from glovedrv.types import Frame

log = logging.getLogger(__name__)

CaptureFactory = Callable[[int | str], Any]  # -> object with isOpened/read/set/get/release (cv2.VideoCapture)


@dataclass(frozen=True)
class ReconnectPolicy:
    fail_reads: int = 3  # consecutive failed reads before the device is taken as lost
    stall_s: float = 2.0  # no frame for this long (while streaming) = lost too
    backoff_initial_s: float = 0.25
    backoff_factor: float = 2.0
    backoff_max_s: float = 1.0  # <= 1 s: streaming resumes within a second of the camera returning
    max_reopen_attempts: int | None = None  # None = keep trying


class CameraSource:
    """interfaces.CaptureSource over a live camera, with reopen-with-backoff."""

    def __init__(self, device: int | str, camera: CameraProfile, *, policy: ReconnectPolicy | None = None,
                 capture_factory: CaptureFactory | None = None, threaded: bool = True,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep) -> None:
        self.device = parse_device(device)
        self.name = f"camera:{self.device}"
        self.camera = camera
        self.policy = policy or ReconnectPolicy()
        self._factory = capture_factory or default_factory
        self._threaded = threaded
        self._clock, self._sleep = clock, sleep
        self._cap: Any = None
        self._state = SourceState.CLOSED
        self.last_error = ""
        self.skipped = 0  # bad frames dropped
        self.dropped = 0  # good frames replaced by a newer one before anyone read them
        self.reconnects = 0  # successful reopens
        self._attempts = 0  # failed reopen attempts in the current outage
        self._delay = self.policy.backoff_initial_s
        self._next_attempt = 0.0
        self._fails = 0
        self._seq = 0
        self._last_frame_t = 0.0
        self._latest: Frame | None = None
        self._last_returned = -1
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------ public

    @property
    def state(self) -> SourceState:
        st = self._state
        if (st is SourceState.STREAMING and self._threaded
                and self._clock() - self._last_frame_t >= self.policy.stall_s):
            return SourceState.RECONNECTING  # the driver is blocked in read(): frames stopped
        return st

    def open(self) -> None:
        self._state = SourceState.OPENING
        dev = self.device
        if isinstance(dev, str) and dev.startswith("/dev/") and not os.path.exists(dev):
            self._fail_open(f"camera {dev}: no such device (is the camera plugged in? `ls /dev/video*`)")
        cap = self._open_device()
        if cap is None:
            self._fail_open(f"camera {dev}: cannot be opened (is it connected, and not in use by another program?)")
        ok, img = cap.read()
        if not ok or img is None:
            cap.release()
            self._fail_open(f"camera {dev}: opened but delivers no frames (try another index or device path)")
        problem = frame_problem(img, (self.camera.width, self.camera.height))
        if problem:
            cap.release()
            self._fail_open(f"camera {dev}: {problem} (camera profile {self.camera.name!r}; pass --camera with a "
                            "profile for this resolution)")
        self._cap = cap
        self._state = SourceState.STREAMING
        self._last_frame_t = self._clock()
        self._stop.clear()
        if self._threaded:
            self._thread = threading.Thread(target=self._run, name=f"glovedrv-{self.name}", daemon=True)
            self._thread.start()
        log.info("%s: streaming %dx%d", self.name, img.shape[1], img.shape[0])

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        """The newest frame not yet returned, waiting up to ``timeout_s``; None when there is none."""
        if self._state in (SourceState.CLOSED, SourceState.FAILED):
            return None
        deadline = self._clock() + timeout_s
        if not self._threaded:
            while True:
                frame = self._step()
                if frame is not None:
                    return frame
                now = self._clock()
                if now >= deadline or self._state is SourceState.FAILED:
                    return None
                if self._state is SourceState.RECONNECTING:
                    self._sleep(max(0.0, min(self._next_attempt, deadline) - now))
        with self._cond:
            while True:
                f = self._latest
                if f is not None and f.seq != self._last_returned:
                    self._last_returned = f.seq
                    return f
                left = deadline - self._clock()
                if left <= 0 or self._state is SourceState.FAILED:
                    return None
                self._cond.wait(left)

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            if self._thread.is_alive():
                log.warning("%s: capture thread did not stop (blocked in the driver)", self.name)
            self._thread = None
        self._release()
        self._state = SourceState.CLOSED

    def __enter__(self) -> CameraSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ state machine

    def _fail_open(self, msg: str) -> None:
        self._state = SourceState.FAILED
        self.last_error = msg
        raise CaptureError(msg)

    def _open_device(self) -> Any:
        try:
            with opencv_quiet():  # a failed open is reported by our own message, not OpenCV's warnings
                cap = self._factory(self.device)
        except Exception as e:  # noqa: BLE001 - a backend may raise anything; it is one failed attempt
            self.last_error = f"{type(e).__name__}: {e}"
            return None
        if cap is None or not cap.isOpened():
            if cap is not None:
                cap.release()
            return None
        w, h = self.camera.width, self.camera.height
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, w)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, h)
        cap.set(cv2.CAP_PROP_FPS, self.camera.fps)
        return cap

    def _release(self) -> None:
        if self._cap is not None:
            try:
                self._cap.release()
            except Exception as e:  # noqa: BLE001 - releasing a vanished device may fail; nothing to do
                log.debug("%s: release failed: %s", self.name, e)
            self._cap = None

    def _lost(self, why: str) -> None:
        self._release()
        self.last_error = why
        self._state = SourceState.RECONNECTING
        self._attempts = 0
        self._delay = self.policy.backoff_initial_s
        self._next_attempt = self._clock() + self._delay
        log.warning("%s: %s; reopening (first try in %.2f s)", self.name, why, self._delay)

    def _step(self) -> Frame | None:
        """One unit of work: a read while streaming, a reopen attempt when due while reconnecting."""
        p = self.policy
        if self._state is SourceState.RECONNECTING:
            now = self._clock()
            if now < self._next_attempt:
                return None
            cap = self._open_device()
            if cap is None:
                self._attempts += 1
                if p.max_reopen_attempts is not None and self._attempts >= p.max_reopen_attempts:
                    self._state = SourceState.FAILED
                    self.last_error = f"camera {self.device}: gave up after {self._attempts} reopen attempts"
                    log.error("%s", self.last_error)
                    return None
                self._delay = min(self._delay * p.backoff_factor, p.backoff_max_s)
                self._next_attempt = now + self._delay
                log.info("%s: reopen attempt %d failed; next in %.2f s", self.name, self._attempts, self._delay)
                return None
            self._cap = cap
            self._fails = 0
            self.reconnects += 1
            self._state = SourceState.STREAMING
            self._last_frame_t = now
            log.warning("%s: reopened after %d failed attempts", self.name, self._attempts)
        if self._state is not SourceState.STREAMING or self._cap is None:
            return None
        try:
            ok, img = self._cap.read()
        except Exception as e:  # noqa: BLE001 - a driver error is a failed read, not a crash
            ok, img = False, None
            self.last_error = f"{type(e).__name__}: {e}"
        now = self._clock()
        if not ok or img is None:
            self._fails += 1
            if self._fails >= p.fail_reads or now - self._last_frame_t >= p.stall_s:
                self._lost(f"{self._fails} failed reads")
            return None
        self._fails = 0
        problem = frame_problem(img, (self.camera.width, self.camera.height))
        if problem:
            self.skipped += 1
            log.warning("%s: skipping frame: %s", self.name, problem)
            if now - self._last_frame_t >= p.stall_s:
                self._lost(f"no usable frame for {now - self._last_frame_t:.1f} s")
            return None
        self._last_frame_t = now
        frame = Frame(image=img, seq=self._seq, timestamp_ns=time.monotonic_ns(), source=self.name)
        self._seq += 1
        return frame

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._state is SourceState.FAILED:
                with self._cond:
                    self._cond.notify_all()
                return
            if self._state is SourceState.RECONNECTING:
                wait = self._next_attempt - self._clock()
                if wait > 0 and self._stop.wait(min(wait, 0.5)):
                    return
            frame = self._step()
            if frame is not None:
                with self._cond:
                    if self._latest is not None and self._latest.seq != self._last_returned:
                        self.dropped += 1
                    self._latest = frame
                    self._cond.notify_all()


def camera_factory(spec: str, ctx: Any) -> CameraSource:
    """SourceFactory for ``--source camera[:INDEX|:PATH]`` (default: the camera profile's ``device``, else 0);
    the ``capture`` setting holds :class:`ReconnectPolicy` fields."""
    import dataclasses
    from collections.abc import Mapping

    from glovedrv.errors import UsageError

    device = parse_device(spec if spec else ctx.camera.device)
    raw = ctx.settings.capture
    if not isinstance(raw, Mapping):
        raise UsageError("setting 'capture' must be a mapping of reconnect options (see docs/frontend.md)")
    known = {f.name for f in dataclasses.fields(ReconnectPolicy)}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise UsageError(f"setting capture.{unknown[0]} is unknown (known: {', '.join(sorted(known))})")
    return CameraSource(device, ctx.camera, policy=ReconnectPolicy(**raw))


@hookimpl
def glovedrv_register_sources(register: Register) -> None:
    """Built-in plugin: ``--source camera``, a live camera reopened with backoff when it disappears."""
    register("camera", camera_factory)
