"""Long uptimes: a stop at any moment (start-up, warm-up, model build, reload) ends the daemon promptly;
posture-model builds are cancellable and end with their pipeline; reloads do not leak.

Every wait here is on an event the code exposes (a log line, a control answer, datagrams, process
exit), never on a guessed sleep.
"""

from __future__ import annotations

import gc
import importlib.util
import json
import logging
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from test_daemon_doubles import FAST, ListSink, PipelineDouble, SourceDouble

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


def _new_hand(hand):
    """A hand of its own proportions: no model ships for it, so its first use builds one."""
    from glovedrv.profile.scale import scaled

    return scaled(hand, 201.0, 91.0, name="newhand")


def test_a_posture_model_build_is_cancelled_by_closing_its_strategy(hand, camera, tmp_path, monkeypatch):
    from glovedrv.temporal.posture import PostureStrategy

    hand = _new_hand(hand)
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
        t0 = time.thread_time()
        strat.close()
        t.join(60.0)  # a failure bound only: the build ends at its next check (one chunk's render)
    finally:
        logger.removeHandler(seen)
        logger.setLevel(level)
    # the daemon never waits for this (it stops within 1 s, test above); an interpreter exit waits at most
    # SHUTDOWN_WAIT_S for the build to reach a check (a bound the code enforces), glovedrv run not at all
    assert not t.is_alive(), "the cancelled build did not end"
    assert time.thread_time() - t0 < 1.0  # closing only sets the cancel event
    assert strat.model is None and not list(tmp_path.rglob("*.npz"))  # nothing half-built cached


def test_a_model_no_strategy_uses_is_freed_with_its_trees(hand, camera, tmp_path):
    from glovedrv.temporal import posture_model as pm
    from glovedrv.temporal.posture import PostureStrategy

    model = pm.posture_model_for(hand, camera, n=120, cache_dir=tmp_path)
    key = id(model)
    strat = PostureStrategy(hand, model)
    strat.prebuild()
    assert strat.wait_trees(60)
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


def _stop_time_tool():
    spec = importlib.util.spec_from_file_location("stop_time", ROOT / "tools" / "stop_time.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


STOP_TIME = _stop_time_tool()


@pytest.mark.parametrize("phase", STOP_TIME.PHASES)
def test_sigterm_ends_the_daemon_process_within_3_s_at_every_phase(phase):
    """SIGTERM at a moment the daemon's log (or its stream) marks; the *process* must be gone within 3 s
    (not only the "stopped" line: the exit skips the interpreter's teardown of the ~600 MiB heap), with
    the phase's exit status and no child process (the renderer, multiprocessing's helpers) left."""
    r = STOP_TIME.stop_at(phase)
    assert r["exit_code"] == STOP_TIME.expected_code(phase), r
    assert r["exit_s"] < 3.0 and r["children_left"] == 0, r
    if phase == "warm-up":
        assert r["datagrams"] == 0 and r["stopped_s"] is not None, r  # stopped before anything streamed
    if phase == "build":  # (the daemon streams while a new hand's model is built: datagrams may have gone out)
        assert r["stopped_s"] is not None, r
    if phase == "rebuild":
        assert r["stopped_s"] is not None and r["stopped_s"] < 3.0, r


def test_the_reload_soak_tool_shows_flat_memory_and_threads(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "soak_reload.py"), "--reloads", "12", "--json"],
                         capture_output=True, text=True, timeout=600)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["ok_answers"] == 12 and r["unchanged_answers"] == 12, r
    assert abs(r["rss_mib_last_third"] - r["rss_mib_first_third"]) <= 0.05 * r["rss_mib_first_third"], r
    assert r["threads_last"] <= r["threads_first"] and r["one_shot_threads_ok"], r
    assert r["sigterm_stopped_s"] < 3.0 and r["exit_code"] == 0, r
    assert r["sigterm_exit_s"] < 3.0, r  # the process, not only the "stopped" line
