"""The daemon's frame-observer hook: called after each estimate was sent, isolated when it raises."""

from __future__ import annotations

import logging

from test_daemon_doubles import ListSink, PipelineDouble, SourceDouble

from glovedrv.daemon import Daemon, DaemonConfig


def test_observers_see_every_estimate_and_a_raising_one_is_isolated(caplog):
    sink = ListSink()
    seen: list[int] = []

    def watch(daemon, item, est):
        assert item.frame.seq == est.seq
        seen.append(est.seq)

    def broken(daemon, item, est):
        raise RuntimeError("observer bug")

    d = Daemon(SourceDouble(n=12, fps=100), PipelineDouble(), [sink], config=DaemonConfig(stats_interval_s=0))
    d.add_observer(broken)
    d.add_observer(watch)
    with caplog.at_level(logging.ERROR), d:
        d.run()
    assert len(seen) == d.processed >= 6 and seen == sorted(set(seen))  # once per estimate, in order
    assert d.observer_errors == d.processed
    assert sum("observer bug" in r.getMessage() for r in caplog.records) == 1  # logged once per streak start
