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
    t.join(1)
    assert got == [9]
    slot.put(10)
    slot.close()
    assert slot.take(1) == 10 and slot.take(1) is None  # closed: pending item still delivered, then None


def test_streams_every_frame_to_udp_with_latency():
    with UdpCollector() as col:
        d = run_daemon(SourceDouble(n=40, fps=200), PipelineDouble(), [UdpSink(f"udp://127.0.0.1:{col.port}")])
        col.wait_for(d.processed)
    st = d.status()
    # every frame is either streamed or counted as dropped (a loaded machine may drop one or two)
    assert d.stop_reason == "source ended" and d.processed + st["source"]["dropped"] == 40
    assert st["source"]["dropped"] <= 4
    pk = [decode(b) for _, b in col.packets]
    assert len(pk) == d.processed and [p.seq for p in pk] == sorted({p.seq for p in pk})
    assert all(np.allclose(p.angles_deg, angles_for(p.seq), atol=1e-4) for p in pk)
    lat_ms = [(t - p.timestamp_ns) / 1e6 for (t, _), p in zip(col.packets, pk, strict=True)]
    assert 0 < np.median(lat_ms) < 50
    assert st["sinks"][0]["sent"] == d.processed == st["sinks"][0]["latency_ms"]["n"]
    assert st["source"]["frames"] == 40 and st["pipeline"]["stages_ms"]["double"]["n"] == d.processed


def test_frames_and_duration_stop_the_loop():
    sink = ListSink()
    d = run_daemon(SourceDouble(n=None, fps=500), PipelineDouble(), [sink], frames=25)
    assert d.stop_reason == "frames" and d.processed == 25 and len(sink.got) >= 24
    t0 = time.monotonic()
    d = run_daemon(SourceDouble(n=None, fps=100), PipelineDouble(), [ListSink()], duration_s=0.3)
    assert d.stop_reason == "duration" and 0.25 < time.monotonic() - t0 < 2.0


def test_slow_pipeline_drops_stale_frames_instead_of_queueing():
    pipe = PipelineDouble(sleep_s=0.02)  # 50 fps pipeline, 200 fps camera
    sink = ListSink()
    d = run_daemon(SourceDouble(n=None, fps=200), pipe, [sink], duration_s=0.5)
    st = d.status()
    assert st["source"]["dropped"] > 20
    assert st["pipeline"]["wait_ms"]["p99"] < 15  # what the pipeline gets is at most one frame old
    seqs = pipe.processed
    assert np.all(np.diff(seqs) >= 1) and seqs[-1] - seqs[0] > len(seqs)  # skipped ahead, in order


def test_a_raising_sink_is_isolated_retried_then_disabled(caplog):
    bad, good = RaisingSink(), ListSink()
    with caplog.at_level(logging.WARNING):
        d = run_daemon(SourceDouble(n=60, fps=200), PipelineDouble(), [bad, good])
    assert len(good.got) == d.processed >= 55  # the other sink got everything
    st = {s["name"]: s for s in d.status()["sinks"]}
    assert st["raising"]["state"] == "disabled" and st["raising"]["failures"] == 3
    assert bad.attempts == 3 and "planned failure" in st["raising"]["last_error"]
    assert "sink raising: disabled after 3 failures" in caplog.text


def test_a_sink_that_recovers_resets_its_failure_count():
    flaky = RaisingSink(fail_first=2, name="flaky")
    d = run_daemon(SourceDouble(n=80, fps=200), PipelineDouble(), [flaky])
    st = d.status()["sinks"][0]
    assert st["state"] == "closed" and st["failures"] == 2 and len(flaky.got) > 50
    assert flaky.opened >= 3  # closed after each failure, reopened on retry


def test_a_blocking_sink_does_not_stall_capture_or_other_sinks():
    hung, good = BlockingSink(), ListSink()
    t0 = time.monotonic()
    d = run_daemon(SourceDouble(n=50, fps=200), PipelineDouble(), [hung, good])
    elapsed = time.monotonic() - t0
    assert len(good.got) == d.processed >= 45
    assert elapsed < 0.25 + 0.5 + 1.5  # frames + the hung sink's stop timeout + slack for a loaded machine
    st = {s["name"]: s for s in d.status()["sinks"]}
    assert st["blocking"]["state"] == "abandoned" and st["blocking"]["dropped"] >= 45
    hung.release.set()


def test_pipeline_errors_skip_the_frame_and_reset_after_a_run_of_them(caplog):
    pipe = PipelineDouble(raise_on={5, 10, 11, 12, 13})
    sink = ListSink()
    with caplog.at_level(logging.ERROR):
        d = run_daemon(SourceDouble(n=30, fps=100), pipe, [sink])
    dropped = d.status()["source"]["dropped"]
    assert d.processed + d.pipeline_errors + dropped == 30 and pipe.resets == 1
    assert d.pipeline_errors == 5 or (dropped > 0 and d.pipeline_errors >= 4)
    assert 5 not in [e.seq for e in sink.got] and sink.got[-1].seq in (28, 29)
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
        d = run_daemon(Flaky(n=20, fps=200), PipelineDouble(), [sink])
    assert d.status()["source"]["errors"] == 2 and len(sink.got) >= 10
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
    src, sink, pipe = SourceDouble(n=None, fps=300), ListSink(), PipelineDouble()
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


def test_stats_line_is_logged_periodically(caplog):
    with caplog.at_level(logging.INFO, logger="glovedrv.daemon"):
        run_daemon(SourceDouble(n=None, fps=100), PipelineDouble(), [ListSink("mysink")], duration_s=0.35,
                   stats_interval_s=0.1)
    lines = [r.getMessage() for r in caplog.records if "fps (capture" in r.getMessage()]
    assert len(lines) >= 2 and "mysink ok" in lines[-1]


def test_a_hung_pipeline_is_reported_and_does_not_block_shutdown(caplog):
    pipe = PipelineDouble(hang_on=5)
    sink = ListSink()
    d = Daemon(SourceDouble(n=None, fps=100), pipe, [sink],
               config=DaemonConfig(stats_interval_s=0, stall_warn_s=0.2, pipeline_stop_timeout_s=0.3,
                                   sink_policy=FAST))
    t0 = time.monotonic()
    with caplog.at_level(logging.WARNING), d:
        threading.Timer(0.6, d.stop, args=("test stop",)).start()
        assert d.run() == "test stop"
    elapsed = time.monotonic() - t0
    pipe.release.set()
    assert elapsed < 2.5  # not the 10 s the frame hangs for
    assert "frame 5 has been processing for" in caplog.text and "abandoned" in caplog.text
    assert not pipe.closed  # never closed under a thread that is still inside it
    assert sink.closed == 1 and d.status()["source"]["dropped"] > 10
