"""`glovedrv run`: a sink that never opens fails the run with a summary; rate-capped estimates are not "sent"."""

from __future__ import annotations

import logging

from test_daemon_doubles import UdpCollector

from glovedrv.cli.main import main


def test_a_sink_that_never_opens_ends_the_run_non_zero_with_a_summary(tmp_path, caplog, monkeypatch):
    monkeypatch.setenv("GLOVEDRV_HOME", str(tmp_path / "home"))
    (tmp_path / "line").mkdir()  # a folder where the device should be: accepted at start, every open fails
    # (a path in a missing folder is refused before anything starts: tests/test_reliability_hostile.py)
    with caplog.at_level(logging.INFO, logger="glovedrv.daemon"):
        rc = main(["run", "--source", "synthetic:open_to_fist", "--pipeline", "truth", "--frames", "20",
                   "--stats-interval", "0", "--no-control", "--sink", f"opengloves:{tmp_path}/line"])
    assert rc == 1
    text = caplog.text
    assert "never opened" in text and f"{tmp_path}/line" in text
    assert "0 sent" in text  # the statistics line is there too


def test_sent_counts_only_the_bundles_the_rate_cap_let_through(tmp_path, caplog, monkeypatch):
    monkeypatch.setenv("GLOVEDRV_HOME", str(tmp_path / "home"))
    with UdpCollector() as col, caplog.at_level(logging.INFO, logger="glovedrv.daemon"):
        rc = main(["run", "--source", "synthetic:open_to_fist", "--pipeline", "truth", "--frames", "30",
                   "--stats-interval", "0", "--no-control", "--no-realtime",
                   "--sink", f"osc://127.0.0.1:{col.port}?rate=2"])
        assert rc == 0
        line = next(r.getMessage() for r in caplog.records if "not written: rate cap" in r.getMessage())
        sent = int(line.split(" sent")[0].rsplit(" ", 1)[1])
        assert col.wait_for(sent)
    assert sent == len(col.packets) and sent < 30, line
