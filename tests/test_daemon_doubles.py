"""Test doubles for the daemon tests (imported by tests/test_daemon_*.py and tests/test_sinks_net_*.py).

- ``PipelineDouble``: stands in for glovedrv.pipeline; turns ``frame.truth["angles"]`` (a (5, 4)
  array the source double puts there) into an Estimate; can raise or sleep on chosen frames.
- ``SourceDouble``: a CaptureSource yielding small frames at a given fps, then ENDED (or forever).
- ``UdpCollector``: a loopback UDP socket on an ephemeral port that records every datagram.
- ``RaisingSink`` / ``BlockingSink`` / ``ListSink``: sinks that fail, block, or record.
- ``run_daemon`` / ``FAST``: run a Daemon to its end with quick sink retries.

The few tests at the bottom check the doubles themselves, so a broken double cannot make
the daemon tests pass vacuously.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable

import numpy as np

from glovedrv.daemon import Daemon, DaemonConfig, SinkPolicy
from glovedrv.errors import SinkError
from glovedrv.interfaces import SourceState
from glovedrv.joints import FINGERS
from glovedrv.pose import WristPose
from glovedrv.types import Estimate, FingerState, Frame

LOCKSTEP_BOUND_S = 30.0  # only a failure bound
FAST = SinkPolicy(max_failures=3, backoff_s=0.01, backoff_max_s=0.02, stop_timeout_s=0.5)  # quick retries


def run_daemon(source, pipeline, sinks, **cfg):
    """Run a Daemon to its end with quick sink retries and no statistics line; returns it (closed)."""
    cfg.setdefault("stats_interval_s", 0)
    cfg.setdefault("sink_policy", FAST)
    d = Daemon(source, pipeline, sinks, config=DaemonConfig(**cfg))
    with d:
        d.run()
    return d


def angles_for(seq: int) -> np.ndarray:
    """A distinct, valid (5, 4) pose per frame number."""
    a = np.zeros((5, 4))
    a[:, 0] = (seq * 3) % 90
    a[:, 2] = (seq * 5) % 60
    a[1:, 1] = ((seq % 11) - 5) * 2.0
    return a


class PipelineDouble:
    """Test double for the estimation pipeline (process/reset/close)."""

    def __init__(self, *, raise_on: set[int] = frozenset(), sleep_s: float = 0.0, hang_on: int | None = None) -> None:
        self.raise_on = set(raise_on)
        self.hang_on = hang_on
        self.release = threading.Event()  # a hung frame returns when this is set (or after 10 s)
        self.sleep_s = sleep_s
        self.processed: list[int] = []
        self.taken = 0  # frames handed to process() so far (raising ones included)
        self.resets = 0
        self.closed = False

    def process(self, frame: Frame) -> Estimate:
        self.taken += 1
        if frame.seq in self.raise_on:
            raise RuntimeError(f"double: planned failure on frame {frame.seq}")
        if self.sleep_s:
            time.sleep(self.sleep_s)
        if frame.seq == self.hang_on:
            self.release.wait(10.0)
        self.processed.append(frame.seq)
        angles = (frame.truth or {}).get("angles", angles_for(frame.seq))
        fingers = {f: FingerState(i != 0, "ik" if i else "aspect_table", 0.9 if i else 0.6)
                   for i, f in enumerate(FINGERS)}
        return Estimate(frame.seq, frame.timestamp_ns, "right", np.asarray(angles, float),
                        WristPose((1.0, 2.0, 350.0), (0.0, 10.0, -5.0)), fingers,
                        timings_ms={"double": 0.01})

    def reset(self) -> None:
        self.resets += 1

    def close(self) -> None:
        self.closed = True


class SourceDouble:
    """CaptureSource double: ``n`` frames (None = endless) at ``fps`` (0 = as fast as asked).

    ``lockstep``: a PipelineDouble, each frame then delivered only once the pipeline has taken the one
    before (latest-frame-wins never drops one, however loaded the machine); or ``ready(seq) -> bool``,
    frame ``seq`` delivered once it says so (e.g. a sink has got every estimate before it). For tests
    that count what happens to every frame rather than how the hand-offs cope with a slow consumer."""

    def __init__(self, n: int | None = 30, fps: float = 200.0, size: tuple[int, int] = (64, 48),
                 name: str = "double", lockstep: PipelineDouble | Callable[[int], bool] | None = None) -> None:
        self.name = name
        pipe = lockstep
        self.ready = (lambda seq: pipe.taken >= seq) if isinstance(pipe, PipelineDouble) else lockstep
        self._waiting_since = 0.0
        self.n = n
        self.fps = fps
        self.size = size
        self._state = SourceState.CLOSED
        self._seq = 0
        self._next = 0.0
        self.opened = 0
        self.closed = 0
        self._img = np.zeros((size[1], size[0], 3), np.uint8)

    @property
    def state(self) -> SourceState:
        return self._state

    def open(self) -> None:
        self.opened += 1
        self._state = SourceState.STREAMING
        self._next = time.monotonic()

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        if self.n is not None and self._seq >= self.n:
            self._state = SourceState.ENDED
            return None
        if self.ready is not None and not self._wait_ready(timeout_s):
            return None  # not yet: the capture thread asks again (and can be stopped meanwhile)
        if self.fps:
            delay = self._next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self._next = max(self._next + 1.0 / self.fps, time.monotonic())  # no catch-up burst
        seq = self._seq
        self._seq += 1
        return Frame(self._img, seq, time.monotonic_ns(), self.name, truth={"angles": angles_for(seq)})

    def _wait_ready(self, timeout_s: float) -> bool:
        """Whether frame ``_seq`` may be delivered, waiting at most ``timeout_s`` (as a read would)."""
        end = time.monotonic() + timeout_s
        while not self.ready(self._seq):  # e.g. the pipeline has not taken the previous frame yet
            now = time.monotonic()
            self._waiting_since = self._waiting_since or now
            if now - self._waiting_since > LOCKSTEP_BOUND_S:
                raise TimeoutError(f"frame {self._seq} not ready to deliver after {LOCKSTEP_BOUND_S} s")
            if now >= end:
                return False
            time.sleep(0.001)
        self._waiting_since = 0.0
        return True

    def close(self) -> None:
        self.closed += 1
        self._state = SourceState.CLOSED


class UdpCollector:
    """Receives datagrams on 127.0.0.1:<ephemeral> on a thread; ``.packets`` is (recv_ns, bytes)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.packets: list[tuple[int, bytes]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            self.packets.append((time.monotonic_ns(), data))

    def wait_for(self, n: int, timeout_s: float = 30.0) -> bool:
        """True once ``n`` datagrams have arrived; ``timeout_s`` only bounds a failure."""
        end = time.monotonic() + timeout_s
        while len(self.packets) < n and time.monotonic() < end:
            time.sleep(0.005)
        return len(self.packets) >= n

    def __enter__(self) -> UdpCollector:
        self._t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._t.join(1.0)
        self.sock.close()


class ListSink:
    def __init__(self, name: str = "list") -> None:
        self.name = name
        self.got: list[Estimate] = []
        self.opened = self.closed = 0

    def open(self) -> None:
        self.opened += 1

    def send(self, estimate: Estimate) -> None:
        self.got.append(estimate)

    def close(self) -> None:
        self.closed += 1


class RaisingSink(ListSink):
    """Raises on every send (or on the first ``fail_first`` sends)."""

    def __init__(self, fail_first: int | None = None, name: str = "raising") -> None:
        super().__init__(name)
        self.fail_first = fail_first
        self.attempts = 0

    def send(self, estimate: Estimate) -> None:
        self.attempts += 1
        if self.fail_first is None or self.attempts <= self.fail_first:
            raise SinkError(f"{self.name}: planned failure {self.attempts}")
        super().send(estimate)


class BlockingSink(ListSink):
    """Blocks in send until released (a hung device)."""

    def __init__(self, name: str = "blocking") -> None:
        super().__init__(name)
        self.release = threading.Event()
        self.returned = 0  # sends that have returned (released, or after 10 s)

    def send(self, estimate: Estimate) -> None:
        self.release.wait(10.0)
        self.returned += 1
        super().send(estimate)


# ------------------------------------------------------------------ the doubles behave

def test_source_double_ends_and_pipeline_double_echoes():
    src = SourceDouble(n=3, fps=0)
    src.open()
    frames = [src.read() for _ in range(4)]
    assert [f.seq for f in frames[:3]] == [0, 1, 2] and frames[3] is None
    assert src.state is SourceState.ENDED
    est = PipelineDouble().process(frames[2])
    assert np.array_equal(est.angles_deg, angles_for(2)) and est.seq == 2


def test_pipeline_double_raises_on_request():
    src = SourceDouble(n=2, fps=0)
    src.open()
    pipe = PipelineDouble(raise_on={1})
    pipe.process(src.read())
    try:
        pipe.process(src.read())
    except RuntimeError as e:
        assert "frame 1" in str(e)
    else:
        raise AssertionError("the double did not raise")
