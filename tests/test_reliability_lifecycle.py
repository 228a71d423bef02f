"""Long uptimes: a stop at any moment (start-up, warm-up, model build, reload) ends the daemon promptly;
posture-model builds are cancellable and end with their pipeline; reloads do not leak.

Every wait here is on an event the code exposes (a log line, a control answer, datagrams, process
exit), never on a guessed sleep.
"""

from __future__ import annotations

import gc
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from test_daemon_doubles import FAST, ListSink, PipelineDouble, SourceDouble, UdpCollector
from test_reliability_signals import DaemonLog

from glovedrv.daemon import Daemon, DaemonConfig

ROOT = Path(__file__).resolve().parents[1]


class _LogEvent(logging.Handler):
    """Sets ``event`` when a record whose message contains ``text`` is logged."""

    def __init__(self, text: str) -> None:
        super().__init__(logging.DEBUG)
        self.text = text
        self.event = threading.Event()

    def emit(self, record: logging.LogRecord) -> None:
        if self.text in record.getMessage():
            self.event.set()


class _SlowWarmUp(PipelineDouble):
    """A pipeline whose warm-up runs until the pipeline is closed (a model build that would take minutes)."""

    def __init__(self) -> None:
        super().__init__()
        self.warming = threading.Event()
        self.cancelled = threading.Event()

    def warm_up(self) -> None:
        self.warming.set()
        self.cancelled.wait(60.0)

    def close(self) -> None:
        super().close()
        self.cancelled.set()


def test_a_stop_during_the_warm_up_ends_within_a_second_and_opens_nothing():
    src, sink, pipe = SourceDouble(n=None), ListSink(), _SlowWarmUp()
    d = Daemon(src, pipe, [sink], config=DaemonConfig(stats_interval_s=0, sink_policy=FAST, warm_up_s=30.0))
    stopped_at: list[float] = []

    def stop_once_warming() -> None:
        assert pipe.warming.wait(10)
        stopped_at.append(time.monotonic())
        d.stop("signal SIGTERM")

    stopper = threading.Thread(target=stop_once_warming)
    stopper.start()
    with d:
        reason = d.run()
    took = time.monotonic() - stopped_at[0]
    stopper.join()
    assert reason == "signal SIGTERM" and took < 1.0, took
    assert src.opened == 0 and sink.opened == 0 and d.control is None  # nothing opened after the stop
    assert pipe.closed and pipe.cancelled.is_set()  # closing the pipeline is what cancels the build


def test_a_posture_model_build_is_cancelled_by_closing_its_strategy(hand, camera, tmp_path, monkeypatch):
    from glovedrv.temporal.posture import PostureStrategy

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # nothing cached: warm_up must build
    seen = _LogEvent("building the posture model")
    logger = logging.getLogger("glovedrv.temporal.posture_model")
    level = logger.level
    logger.setLevel(logging.INFO)
    logger.addHandler(seen)
    try:
        strat = PostureStrategy(hand, camera=camera)
        t = threading.Thread(target=strat.warm_up)
        t.start()
        assert seen.event.wait(60), "the build did not start"
        t0 = time.monotonic()
        strat.close()
        t.join(5.0)
        took = time.monotonic() - t0
    finally:
        logger.removeHandler(seen)
        logger.setLevel(level)
    # the daemon never waits for this (it stops within 1 s, test above); the process exit waits at most
    # SHUTDOWN_WAIT_S for the build to reach a check: one chunk's render, well under that on a loaded machine
    assert not t.is_alive() and took < 2.0, took
    assert strat.model is None and not list(tmp_path.rglob("*.npz"))  # nothing half-built cached


def test_a_model_no_strategy_uses_is_freed_with_its_trees(hand, camera, tmp_path):
    from glovedrv.temporal import posture_model as pm
    from glovedrv.temporal.posture import PostureStrategy

    model = pm.posture_model_for(hand, camera, n=120, cache_dir=tmp_path)
    key = id(model)
    strat = PostureStrategy(hand, model)
    strat.prebuild()
    assert key in pm._TREES and pm._TREES[key]
    paths = [p for p, m in pm._MODELS.items() if m is model]
    assert paths
    del strat, model
    gc.collect()
    assert key not in pm._TREES and all(p not in pm._MODELS for p in paths)


def test_a_pipeline_close_cancels_its_strategies(hand, camera, tmp_path, monkeypatch):
    """The daemon closes the old pipeline at a reload and at stop: that reaches the posture strategy."""
    from glovedrv.hookspecs import ComponentContext
    from glovedrv.pipeline import build_pipeline
    from glovedrv.plugins import collect, get_plugin_manager

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    pipe = build_pipeline(ComponentContext(hand, camera, {}), collect(get_plugin_manager(load_entrypoints=False)))
    posture = pipe.strategies["posture"]
    posture = getattr(posture, "inner", posture)
    pipe.close()
    assert posture._stop.is_set()


# ---------------------------------------------------------------- real daemons, SIGTERM at chosen moments


def _daemon(tmp_path: Path, tag: str, port: int, *extra: str, cache: Path | None = None) -> subprocess.Popen:
    env = {**os.environ, "GLOVEDRV_RUNTIME_DIR": str(tmp_path / f"rt_{tag}"), "GLOVEDRV_HOME": str(tmp_path / "h")}
    if cache is not None:
        env["XDG_CACHE_HOME"] = str(cache)
    argv = [sys.executable, "-m", "glovedrv", "-v", "run", "--source", "synthetic", "--stats-interval", "0",
            "--instance", tag,
            "--sink", f"udp://127.0.0.1:{port}", *extra]
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)


STOPPED = "stopped (signal SIGTERM)"


def _sigterm(proc: subprocess.Popen, log: DaemonLog) -> tuple[float, float]:
    """SIGTERM, then (seconds until the daemon logs that it stopped, seconds until the process exited).

    The first is the daemon's promise (within 3 s: every thread joined, sinks flushed, source and
    control socket closed); the second adds the interpreter's own teardown of a large heap, which on
    a heavily loaded machine can take seconds more."""
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    exit_s = time.monotonic() - t0
    log.text()
    return log.when.get(STOPPED, float("inf")) - t0, exit_s


def test_sigterm_during_the_warm_up_model_build_ends_the_daemon_within_3_s(tmp_path):
    with UdpCollector() as col:
        proc = _daemon(tmp_path, "build", col.port, "--pipeline", "estimator", cache=tmp_path / "cache")
        log = DaemonLog(proc, ("building the posture model", STOPPED))
        try:
            assert log.events["building the posture model"].wait(120), log.text()[-3000:]
        finally:
            stopped_s, exit_s = _sigterm(proc, log)
    assert stopped_s < 3.0 and proc.returncode == 0, (stopped_s, exit_s)
    assert not col.packets  # stopped before streaming: nothing was sent


def test_sigterm_after_edited_reloads_ends_the_daemon_within_3_s(tmp_path):
    """Each reload brings a new geometry, whose posture model build starts; the stop cancels it."""
    import yaml

    from glovedrv.daemon.control import request
    from glovedrv.profile.io import builtin_profiles_dir

    prof = yaml.safe_load((builtin_profiles_dir() / "default_right.yaml").read_text())
    hand = tmp_path / "hand.yaml"
    hand.write_text(yaml.safe_dump(prof))
    with UdpCollector() as col:
        proc = _daemon(tmp_path, "reload", col.port, "--pipeline", "estimator", "--profile", str(hand))
        log = DaemonLog(proc, (STOPPED,))
        try:
            assert col.wait_for(3, timeout_s=120), "the daemon did not stream"
            for i in range(3):
                prof["fingers"]["index"]["lengths_mm"]["proximal"] = 46.0 + i
                hand.write_text(yaml.safe_dump(prof))
                answer = request({"cmd": "reload"}, path=tmp_path / "rt_reload" / "reload.sock", timeout_s=60)
                assert answer["ok"] and not answer.get("unchanged"), answer
            n = len(col.packets)
            assert col.wait_for(n + 3, timeout_s=60), "no stream after the reloads"
        finally:
            stopped_s, exit_s = _sigterm(proc, log)
    assert stopped_s < 3.0 and proc.returncode == 0, (stopped_s, exit_s)


def test_the_reload_soak_tool_shows_flat_memory_and_threads(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "soak_reload.py"), "--reloads", "12", "--json"],
                         capture_output=True, text=True, timeout=600)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["ok_answers"] == 12 and r["unchanged_answers"] == 12, r
    assert abs(r["rss_mib_last"] - r["rss_mib_first"]) <= 0.05 * r["rss_mib_first"], r
    assert r["threads_last"] <= r["threads_first"] and r["sigterm_stopped_s"] < 3.0 and r["exit_code"] == 0, r


@pytest.mark.parametrize("moment", ["start-up", "reload"])
def test_sigterm_at_start_up_and_right_after_a_reload_ends_within_3_s(tmp_path, moment):
    with UdpCollector() as col:
        proc = _daemon(tmp_path, f"m{moment[0]}", col.port, "--pipeline", "truth")
        log = DaemonLog(proc, (STOPPED,))
        try:
            if moment == "reload":
                assert col.wait_for(3, timeout_s=60)
                proc.send_signal(signal.SIGHUP)
        finally:
            stopped_s, exit_s = _sigterm(proc, log)
    # at start-up the signal may come before the daemon exists: Python's default then ends it at once
    assert stopped_s < 3.0 or (moment == "start-up" and proc.returncode == -signal.SIGTERM), (stopped_s, exit_s)
