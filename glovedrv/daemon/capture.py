"""The capture thread: reads frames from a source into a latest-frame-wins slot."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

from glovedrv.daemon.slot import LatestSlot
from glovedrv.daemon.stats import RateMeter, Window
from glovedrv.interfaces import CaptureSource, SourceState
from glovedrv.types import Frame

log = logging.getLogger(__name__)

MAX_CLOCK_SKEW_NS = 2_000_000_000  # a source timestamp older than this (or in the future) is not trusted


@dataclass(frozen=True)
class CapturedFrame:
    """A frame plus when the daemon got it, both on ``time.monotonic_ns``."""

    frame: Frame
    capture_ns: int  # capture time used for latency: the source's timestamp if plausible, else arrival_ns
    arrival_ns: int  # when ``source.read`` returned it
    read_ms: float  # how long ``read`` took (includes waiting for the camera / pacing)


def capture_time_ns(frame_ts_ns: int, arrival_ns: int) -> int:
    """The source's timestamp when it is on this host's monotonic clock and not in the future, else arrival."""
    if arrival_ns - MAX_CLOCK_SKEW_NS <= frame_ts_ns <= arrival_ns:
        return int(frame_ts_ns)
    return int(arrival_ns)


class CaptureThread(threading.Thread):
    """Reads ``source`` until stopped, the source ends, or it fails; never blocks on the consumer.

    A ``read`` that raises (a plugin bug) is logged with the source's name and retried
    after a short pause; after ``max_errors`` consecutive errors the thread gives up
    (``failed``), as it does when the source reports :attr:`SourceState.FAILED`.
    """

    def __init__(self, source: CaptureSource, slot: LatestSlot[CapturedFrame], *, read_timeout_s: float = 0.5,
                 max_errors: int = 20) -> None:
        super().__init__(name=f"glovedrv-capture[{getattr(source, 'name', '?')}]", daemon=True)
        self.source = source
        self.slot = slot
        self.read_timeout_s = read_timeout_s
        self.max_errors = max_errors
        self._stop_evt = threading.Event()
        self.frames = 0
        self.errors = 0
        self.last_error = ""
        self.ended = False  # the source has no more frames
        self.failed = False
        self.finished = threading.Event()
        self.fps = RateMeter()
        self.read_ms = Window()

    def stop(self) -> None:
        self._stop_evt.set()

    def run(self) -> None:
        consecutive = 0
        try:
            while not self._stop_evt.is_set():
                t0 = time.monotonic_ns()
                try:
                    frame = self.source.read(self.read_timeout_s)
                except Exception as e:  # noqa: BLE001 - isolate a misbehaving source plugin
                    self.errors += 1
                    consecutive += 1
                    self.last_error = f"{type(e).__name__}: {e}"
                    log.error("source %s: read raised (%d in a row): %s", self.source.name, consecutive,
                              self.last_error)
                    if consecutive >= self.max_errors:
                        self.failed = True
                        log.error("source %s: giving up after %d errors in a row", self.source.name, consecutive)
                        return
                    self._stop_evt.wait(min(0.05 * consecutive, 1.0))
                    continue
                t1 = time.monotonic_ns()
                if frame is None:
                    state = self.source.state
                    if state is SourceState.ENDED:
                        self.ended = True
                        log.info("source %s ended after %d frames", self.source.name, self.frames)
                        return
                    if state is SourceState.FAILED:
                        self.failed = True
                        self.last_error = str(getattr(self.source, "last_error", "") or "source failed")
                        log.error("source %s failed: %s", self.source.name, self.last_error)
                        return
                    continue  # timeout or reconnecting: the source logs its own state
                consecutive = 0
                self.frames += 1
                self.fps.tick(t1)
                self.read_ms.add((t1 - t0) / 1e6)
                self.slot.put(CapturedFrame(frame, capture_time_ns(frame.timestamp_ns, t1), t1, (t1 - t0) / 1e6))
        finally:
            self.finished.set()
