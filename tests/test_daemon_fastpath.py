"""The daemon's latency work: warm-up before streaming, the GC freeze, inline sends to sinks that
cannot block (and their fall-back to the worker thread when they fail)."""

from __future__ import annotations

import gc
import threading

from test_daemon_doubles import ListSink, PipelineDouble, RaisingSink, SourceDouble, UdpCollector, run_daemon

from glovedrv.daemon.runner import warm_pipeline
from glovedrv.daemon.sinkworker import SinkWorker, inline_ok
from glovedrv.sinks.udp import UdpSink


class Prebuilding:
    def __init__(self, log, fail=False):
        self.log, self.fail = log, fail

    def prebuild(self):
        self.log.append("prebuild")
        if self.fail:
            raise RuntimeError("no trees today")


class Wrapped:  # what glovedrv.pipeline.IsolatedStrategy looks like from outside
    def __init__(self, inner):
        self.inner = inner


class WarmPipeline(PipelineDouble):
    def __init__(self, hold_warm_up=False, fail_prebuild=False, **kw):
        super().__init__(**kw)
        self.log: list[str] = []
        self.warm_release = threading.Event()  # with hold_warm_up, the warm-up runs until this is set
        if not hold_warm_up:
            self.warm_release.set()
        self.warm_done = threading.Event()
        self.strategies = {"p": Wrapped(Prebuilding(self.log, fail_prebuild)), "plain": object()}
        self.frozen_at_first_frame = None

    def warm_up(self):
        self.log.append("warm_up")
        self.warm_release.wait(60.0)
        self.warm_done.set()

    def process(self, frame):
        if not self.log or self.log[-1] != "frame":
            self.frozen_at_first_frame = gc.get_freeze_count()
        self.log.append("frame")
        return super().process(frame)




def test_warm_up_and_prebuild_run_before_the_first_frame_and_the_gc_is_frozen_meanwhile():
    before = gc.get_freeze_count()
    p = WarmPipeline()
    d = run_daemon(SourceDouble(n=5, fps=50, lockstep=p), p, [ListSink()])
    assert d.processed >= 4  # (latest-frame-wins may drop one on a busy machine)
    assert p.log[:2] == ["warm_up", "prebuild"] and p.log[2:] == ["frame"] * d.processed
    assert p.frozen_at_first_frame > before  # start-up objects were out of the collector's sight while streaming
    assert gc.get_freeze_count() == before  # ... and handed back when the daemon stopped


def test_warm_up_waits_at_most_its_budget(caplog):
    p = WarmPipeline(hold_warm_up=True)  # a warm-up that would not end by itself
    try:
        d = run_daemon(SourceDouble(n=3, fps=50), p, [ListSink()], warm_up_s=0.1, freeze_gc=False)
        assert d.processed >= 1 and not p.warm_done.is_set()  # streamed while the warm-up still ran
    finally:
        p.warm_release.set()
    assert any("not ready" in r.getMessage() for r in caplog.records)


def test_warm_up_off_and_failures_do_not_stop_the_stream(caplog):
    p = WarmPipeline(fail_prebuild=True)
    d = run_daemon(SourceDouble(n=3, fps=50), p, [ListSink()])
    assert d.processed >= 2 and "prebuild" in p.log
    assert any("no trees today" in r.getMessage() for r in caplog.records)
    p2 = WarmPipeline()
    run_daemon(SourceDouble(n=2, fps=50), p2, [ListSink()], warm_up_s=0)
    assert "warm_up" not in p2.log
    warm_pipeline(object())  # nothing to warm: no error


class ThreadSink(ListSink):
    def __init__(self, name="threads", nonblocking=None, fail_on=()):
        super().__init__(name)
        if nonblocking is not None:
            self.nonblocking = nonblocking
        self.threads: list[int] = []
        self.fail_on = set(fail_on)

    def send(self, estimate):
        self.threads.append(threading.get_ident())
        if len(self.threads) - 1 in self.fail_on:  # the n-th call (from 0) fails
            raise OSError("gone for a moment")
        super().send(estimate)


def test_nonblocking_sinks_are_sent_on_the_pipeline_thread_others_on_their_worker():
    fast, slow = ThreadSink("fast", nonblocking=True), ThreadSink("slow")
    pipe = PipelineDouble()
    # frame 1 on only once the worker has opened the sink and sent frame 0 (from then on sends go inline)
    d = run_daemon(SourceDouble(n=30, fps=100, lockstep=lambda seq: pipe.taken >= seq and (seq < 1 or fast.got)),
                   pipe, [fast, slow])
    assert d.processed >= 25 and len(fast.got) == d.processed
    w_fast, w_slow = d.workers
    assert w_fast.inline and not w_slow.inline
    assert w_fast.inline_sent >= d.processed - 3  # all but the first (opened on the worker) and any overlap
    assert len(set(fast.threads[1:])) == 1 and fast.threads[-1] != w_fast._thread.ident
    assert w_slow.inline_sent == 0 and set(slow.threads) == {w_slow._thread.ident}


def test_a_failing_inline_sink_goes_back_to_its_worker_and_recovers():
    s = ThreadSink("flaky", nonblocking=True, fail_on={5})
    pipe = PipelineDouble()
    d = run_daemon(SourceDouble(n=40, fps=100, lockstep=pipe), pipe, [s])
    w = d.workers[0]
    assert w.failures == 1 and w.state in ("ok", "closed")
    assert w.inline_sent > 10 and w.sent >= 25  # reopened on the worker, then inline again
    assert w._thread.ident in s.threads[6:]  # the retry after the failure ran on the worker thread


def test_the_udp_sink_is_inline_and_streams():
    assert inline_ok(UdpSink("udp://127.0.0.1:9")) and not inline_ok(ListSink()) and not inline_ok(RaisingSink())
    assert not SinkWorker(UdpSink("udp://127.0.0.1:9"), inline=False).inline
    with UdpCollector() as col:
        pipe = PipelineDouble()
        ready = lambda seq: pipe.taken >= seq and (seq < 1 or col.packets)  # noqa: E731 - frame 1 once 0 is out
        d = run_daemon(SourceDouble(n=20, fps=100, lockstep=ready), pipe, [UdpSink(f"udp://127.0.0.1:{col.port}")])
        assert col.wait_for(d.processed) and d.processed >= 16
    assert d.workers[0].inline_sent >= d.processed - 3 and d.workers[0].status()["inline"] == d.workers[0].inline_sent


class AfterFramePipeline(PipelineDouble):
    """A pipeline with ``after_frame``: records the order of process / after_frame calls."""

    def __init__(self, log, fail_after_on=frozenset(), **kw):
        super().__init__(**kw)
        self.log, self.fail_after_on, self.deferred = log, set(fail_after_on), []

    def process(self, frame, *, defer_after_frame=False):
        self.deferred.append(defer_after_frame)
        est = super().process(frame)
        self.log.append(("process", frame.seq))
        return est

    def after_frame(self):
        seq = self.processed[-1]
        self.log.append(("after", seq))
        if seq in self.fail_after_on:
            raise RuntimeError("double: after_frame failure")


class LoggingSink(ListSink):
    nonblocking = True

    def __init__(self, log):
        super().__init__("logging")
        self.log = log

    def send(self, estimate):
        super().send(estimate)
        self.log.append(("send", estimate.seq))


def test_after_frame_runs_once_the_inline_datagram_is_out_and_its_failure_is_isolated(caplog):
    log: list = []
    pipe = AfterFramePipeline(log, fail_after_on={4})
    d = run_daemon(SourceDouble(n=20, fps=100, lockstep=pipe), pipe, [LoggingSink(log)])
    assert d.processed == 20 and all(pipe.deferred)
    inline = [seq for kind, seq in log if kind == "send"][1:]  # frame 0's send ran on the worker (opening)
    for seq in inline:
        i = log.index(("process", seq))
        assert log[i + 1:i + 3] == [("send", seq), ("after", seq)]
    assert len(inline) >= 15 and ("after", 4) in log and ("process", 5) in log
    assert "after_frame raised on frame 4" in caplog.text
    assert "after_frame" in d.status()["pipeline"]["stages_ms"]


def test_a_pipeline_without_after_frame_is_called_as_before():
    pipe = PipelineDouble()  # process(frame) only: no keyword
    d = run_daemon(SourceDouble(n=10, fps=100, lockstep=pipe), pipe, [ListSink()])
    assert d.processed == 10 and "after_frame" not in d.status()["pipeline"]["stages_ms"]


def test_run_rejects_a_negative_warm_up(capsys, tmp_path, monkeypatch):
    from glovedrv.cli.main import main

    monkeypatch.setenv("GLOVEDRV_RUNTIME_DIR", str(tmp_path / "rt"))
    assert main(["run", "--pipeline", "truth", "--stats-interval", "0", "--warm-up", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--warm-up" in err[0]
