"""The run loop with the pipeline double: streaming, stop conditions, latest-frame-wins, isolation."""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import pytest
from test_daemon_doubles import (
    FAST,
    BlockingSink,
    ListSink,
    PipelineDouble,
    RaisingSink,
    SourceDouble,
    UdpCollector,
    angles_for,
    run_daemon,
)

from glovedrv.daemon import Daemon, DaemonConfig, LatestSlot
from glovedrv.daemon.capture import capture_time_ns
from glovedrv.errors import CaptureError
from glovedrv.sinks.protocol import decode
from glovedrv.sinks.udp import UdpSink


def test_latest_slot_keeps_only_the_newest_and_counts_drops():
    slot: LatestSlot[int] = LatestSlot()
    assert slot.take(0.01) is None
    assert slot.put(1) is False and slot.put(2) is True and slot.put(3) is True
    assert slot.take(0) == 3 and slot.dropped == 2 and slot.take(0.01) is None
    got = []
    t = threading.Thread(target=lambda: got.append(slot.take(2.0)))
    t.start()
    time.sleep(0.05)
    slot.put(9)
    t.join(30)
    assert got == [9]
    slot.put(10)
    slot.close()
    assert slot.take(1) == 10 and slot.take(1) is None  # closed: pending item still delivered, then None


def test_streams_every_frame_to_udp_with_latency():
    with UdpCollector() as col:  # each frame once the datagram before it has arrived: none dropped on the way
        d = run_daemon(SourceDouble(n=40, fps=200, lockstep=lambda seq: len(col.packets) >= seq), PipelineDouble(),
                       [UdpSink(f"udp://127.0.0.1:{col.port}")])
        col.wait_for(d.processed)
    st = d.status()
    # every frame is streamed (in lockstep the hand-off never has to drop one, however loaded the machine)
    assert d.stop_reason == "source ended" and d.processed == 40 and st["source"]["dropped"] == 0
    pk = [decode(b) for _, b in col.packets]
    assert len(pk) == d.processed and [p.seq for p in pk] == sorted({p.seq for p in pk})
    assert all(np.allclose(p.angles_deg, angles_for(p.seq), atol=1e-4) for p in pk)
    lat_ms = [(t - p.timestamp_ns) / 1e6 for (t, _), p in zip(col.packets, pk, strict=True)]
    assert 0 < np.median(lat_ms) < 250  # milliseconds (a clock mixed up would show as seconds or negative)
    assert st["sinks"][0]["sent"] == d.processed == st["sinks"][0]["latency_ms"]["n"]
    assert st["source"]["frames"] == 40 and st["pipeline"]["stages_ms"]["double"]["n"] == d.processed


def test_frames_and_duration_stop_the_loop():
    sink = ListSink()
    d = run_daemon(SourceDouble(n=None, fps=500, lockstep=lambda seq: len(sink.got) >= seq), PipelineDouble(),
                   [sink], frames=25)
    assert d.stop_reason == "frames" and d.processed == 25 and len(sink.got) == 25
    t0 = time.monotonic()
    d = run_daemon(SourceDouble(n=None, fps=100), PipelineDouble(), [ListSink()], duration_s=0.3)
    # an endless source, so only the duration can have stopped it; never before it was up
    assert d.stop_reason == "duration" and time.monotonic() - t0 >= 0.3


def test_slow_pipeline_drops_stale_frames_instead_of_queueing():
    pipe = PipelineDouble(sleep_s=0.02)  # a 50 fps pipeline behind a camera as fast as it is read
    d = run_daemon(SourceDouble(n=None, fps=0), pipe, [ListSink()], frames=15)
    st = d.status()
    assert st["source"]["dropped"] > 20 and st["source"]["frames"] >= st["source"]["dropped"] + d.processed
    # what the pipeline gets is the newest frame, not the next of a queue: in order, skipping ahead
    # (a queue would hand it 0, 1, 2, ...)
    steps = np.diff(pipe.processed)
    assert np.all(steps >= 1) and np.median(steps) > 1, pipe.processed


def test_a_raising_sink_is_isolated_retried_then_disabled(caplog):
    bad, good = RaisingSink(), ListSink()
    with caplog.at_level(logging.WARNING):  # in lockstep with the good sink: however loaded, nothing is dropped
        d = run_daemon(SourceDouble(n=60, fps=200, lockstep=lambda seq: len(good.got) >= seq), PipelineDouble(),
                       [bad, good])
    assert len(good.got) == d.processed == 60  # the other sink got everything
    st = {s["name"]: s for s in d.status()["sinks"]}
    assert st["raising"]["state"] == "disabled" and st["raising"]["failures"] == 3
    assert bad.attempts == 3 and "planned failure" in st["raising"]["last_error"]
    assert "sink raising: disabled after 3 failures" in caplog.text


def test_a_sink_that_recovers_resets_its_failure_count():
    flaky = RaisingSink(fail_first=2, name="flaky")
    src = SourceDouble(n=80, fps=200)
    d = Daemon(src, PipelineDouble(), [flaky], config=DaemonConfig(stats_interval_s=0, sink_policy=FAST))
    w = d.workers[0]
    # each frame once the sink's worker has dealt with the one before (sent, failed, skipped in backoff, dropped)
    src.ready = lambda seq: flaky.attempts + w.skipped + w.dropped >= seq
    with d:
        d.run()
    st = d.status()["sinks"][0]
    assert st["state"] == "closed" and st["failures"] == 2 and d.processed == 80
    assert len(flaky.got) == 80 - 2 - w.skipped - w.dropped >= 70  # all but the 2 failed and those skipped meanwhile
    assert flaky.opened >= 3  # closed after each failure, reopened on retry


def test_a_blocking_sink_does_not_stall_capture_or_other_sinks():
    hung, good = BlockingSink(), ListSink()
    d = run_daemon(SourceDouble(n=50, fps=200, lockstep=lambda seq: len(good.got) >= seq), PipelineDouble(),
                   [hung, good])
    assert len(good.got) == d.processed == 50
    assert hung.returned == 0  # the daemon stopped while the hung send was still inside (it waits 10 s)
    st = {s["name"]: s for s in d.status()["sinks"]}
    assert st["blocking"]["state"] == "abandoned" and st["blocking"]["dropped"] >= 45
    hung.release.set()


def test_pipeline_errors_skip_the_frame_and_reset_after_a_run_of_them(caplog):
    pipe = PipelineDouble(raise_on={5, 10, 11, 12, 13})
    sink = ListSink()
    with caplog.at_level(logging.ERROR):
        d = run_daemon(SourceDouble(n=30, fps=100, lockstep=pipe), pipe, [sink])
    dropped = d.status()["source"]["dropped"]
    assert d.processed + d.pipeline_errors + dropped == 30 and pipe.resets == 1
    assert d.pipeline_errors == 5 and dropped == 0
    assert 5 not in [e.seq for e in sink.got] and sink.got[-1].seq == 29
    assert "planned failure on frame 5" in caplog.text
    assert pipe.closed


def test_a_source_whose_read_raises_is_isolated(caplog):
    class Flaky(SourceDouble):
        def read(self, timeout_s=1.0):
            f = super().read(timeout_s)
            if f is not None and f.seq in (3, 4):
                raise OSError("usb hiccup")
            return f

    sink = ListSink()
    with caplog.at_level(logging.ERROR):
        # each frame once the sink has every frame delivered before it (3 and 4 never are)
        d = run_daemon(Flaky(n=20, fps=200, lockstep=lambda seq: len(sink.got) >= seq - len({3, 4} & {*range(seq)})),
                       PipelineDouble(), [sink])
    assert d.status()["source"]["errors"] == 2 and len(sink.got) == 18
    assert "usb hiccup" in caplog.text


def test_source_open_failure_is_one_capture_error_and_closes_the_pipeline():
    class NoDevice(SourceDouble):
        def open(self):
            raise RuntimeError("no such device")

    pipe = PipelineDouble()
    with pytest.raises(CaptureError, match="open failed.*no such device"):
        with Daemon(NoDevice(), pipe, [ListSink()]):
            pass
    assert pipe.closed


def test_shutdown_closes_everything_and_flushes():
    sink, pipe = ListSink(), PipelineDouble()
    src = SourceDouble(n=None, fps=300, lockstep=lambda seq: len(sink.got) >= seq)
    d = Daemon(src, pipe, [sink], config=DaemonConfig(frames=10, stats_interval_s=0))
    with d:
        d.run()
    assert src.closed == 1 and sink.opened == 1 and sink.closed == 1
    # every estimate made reached the sink, the last one included (frames the latest-frame slot
    # skipped under load were never estimated, so they are not expected)
    assert d.processed == 10 and [e.seq for e in sink.got] == list(pipe.processed)
    assert not d.capture.is_alive()


def test_stop_from_another_thread():
    d = Daemon(SourceDouble(n=None, fps=100), PipelineDouble(), [], config=DaemonConfig(stats_interval_s=0))
    with d:
        threading.Timer(0.2, d.stop, args=("test stop",)).start()
        assert d.run() == "test stop"


def test_capture_time_prefers_plausible_source_timestamps():
    assert capture_time_ns(9_000_000_000, 10_000_000_000) == 9_000_000_000
    assert capture_time_ns(33_333_333, 10_000_000_000) == 10_000_000_000  # seq/fps clock: not monotonic
    assert capture_time_ns(11_000_000_000, 10_000_000_000) == 10_000_000_000  # in the future


class _StopOnLog(logging.Handler):
    """Stops ``daemon`` once ``count`` records containing ``text`` were logged (the test's event)."""

    def __init__(self, daemon: Daemon, text: str, count: int = 1) -> None:
        super().__init__(logging.DEBUG)
        self.daemon, self.text, self.count = daemon, text, count
        self.seen: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        msg = record.getMessage()
        if self.text in msg:
            self.seen.append(msg)
            if len(self.seen) >= self.count:
                self.daemon.stop("test stop")


def _run_until_logged(d: Daemon, text: str, count: int = 1, logger: str = "glovedrv.daemon") -> _StopOnLog:
    """Run ``d`` (an endless source) until ``text`` has been logged ``count`` times (30 s failure bound)."""
    h = _StopOnLog(d, text, count)
    lg = logging.getLogger(logger)
    old = lg.level
    lg.addHandler(h)
    lg.setLevel(logging.DEBUG)
    bound = threading.Timer(30.0, d.stop, args=("test bound",))
    try:
        with d:
            bound.start()
            d.run()
    finally:
        bound.cancel()
        lg.removeHandler(h)
        lg.setLevel(old)
    assert d.stop_reason == "test stop", f"{text!r} logged {len(h.seen)} of {count} times within 30 s"
    return h


def test_stats_line_is_logged_periodically():
    d = Daemon(SourceDouble(n=None, fps=100), PipelineDouble(), [ListSink("mysink")],
               config=DaemonConfig(stats_interval_s=0.1, sink_policy=FAST))
    h = _run_until_logged(d, "fps (capture", 2)
    assert "mysink ok" in h.seen[-1]


def test_a_hung_pipeline_is_reported_and_does_not_block_shutdown(caplog):
    pipe = PipelineDouble(hang_on=5)
    sink = ListSink()
    d = Daemon(SourceDouble(n=None, fps=100), pipe, [sink],
               config=DaemonConfig(stats_interval_s=0, stall_warn_s=0.2, pipeline_stop_timeout_s=0.3,
                                   sink_policy=FAST))
    with caplog.at_level(logging.WARNING):
        _run_until_logged(d, "frame 5 has been processing for")  # stopped once the stall is reported
    still_hung = 5 not in pipe.processed  # the frame hangs for 10 s: shutdown did not wait for it
    pipe.release.set()
    assert still_hung
    assert "frame 5 has been processing for" in caplog.text and "abandoned" in caplog.text
    assert not pipe.closed  # never closed under a thread that is still inside it
    # the capture went on beside the hung frame: frames replaced each other in the slot (at least one arrived
    # after the slot had filled; how many depends on how long the machine took to report the stall)
    assert sink.closed == 1 and d.status()["source"]["dropped"] >= 1
