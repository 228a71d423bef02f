"""The daemon: capture thread -> latest-frame slot -> pipeline thread -> one worker per sink.

The pipeline thread runs one pipeline per hand (two hands in one view: a right and a left
profile, told apart by their back-of-hand marker ids); each hand's estimate goes to the sinks
as soon as it is ready, the first hand's before the second is estimated.

Use it as a context manager (it owns the source, the sink workers, the capture
thread and the control socket) and call :meth:`Daemon.run`, which blocks until
``--frames``/``--duration`` is reached, the source ends, or :meth:`Daemon.stop`
is called (SIGINT/SIGTERM, the ``stop`` control command). See docs/daemon.md.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import glovedrv
from glovedrv.daemon.capture import CapturedFrame, CaptureThread
from glovedrv.daemon.control import ControlServer
from glovedrv.daemon.sinkworker import SinkPolicy, SinkWorker
from glovedrv.daemon.slot import LatestSlot
from glovedrv.daemon.stats import RateMeter, Window, thread_census
from glovedrv.errors import CaptureError, GlovedrvError, clip
from glovedrv.hookspecs import ComponentContext
from glovedrv.interfaces import CaptureSource, Sink
from glovedrv.plugins import call_lifecycle
from glovedrv.types import Estimate, Frame

log = logging.getLogger(__name__)


class Pipeline(Protocol):
    """What the daemon needs from ``glovedrv.pipeline.build_pipeline(ctx, registry)``."""

    def process(self, frame: Frame) -> Estimate: ...

    def reset(self) -> None: ...

    # optional: ``after_frame()``; then ``process`` takes ``defer_after_frame=True`` and the daemon runs
    # ``after_frame()`` once the frame's datagrams were sent (glovedrv.pipeline.EstimationPipeline)

    def close(self) -> None: ...


@dataclass(frozen=True)
class Components:
    """What a reload/switch produces: new context and pipeline, and a new source when the camera changed.

    ``others``: the pipelines of the other hands (two hands in one daemon), after ``pipeline``.
    """

    ctx: ComponentContext
    pipeline: Pipeline
    source: CaptureSource | None = None
    others: tuple[Pipeline, ...] = ()


# (profile or None, camera or None) -> Components; the daemon's own pipeline back (and no source) = nothing changed
Reloader = Callable[[str | None, str | None], Components]
# called on the pipeline thread after each frame's datagrams were sent: (daemon, captured frame, estimate sent)
FrameObserver = Callable[["Daemon", CapturedFrame, Estimate], None]


@dataclass(frozen=True)
class DaemonConfig:
    frames: int | None = None  # stop after this many estimates
    duration_s: float | None = None  # stop after this many seconds
    stats_interval_s: float = 5.0  # periodic stats log line (0 = off)
    control_path: Path | None = None  # Unix control socket (None = no control channel)
    sink_policy: SinkPolicy = SinkPolicy()
    pipeline_reset_after: int = 3  # consecutive pipeline errors before pipeline.reset()
    stall_warn_s: float = 1.0  # log a warning when one pipeline.process call runs longer
    pipeline_stop_timeout_s: float = 3.0  # at stop, how long to wait for the frame being processed
    warm_up_s: float = 30.0  # before streaming, wait this long at most for the pipeline to be ready (0 = don't)
    freeze_gc: bool = True  # after start-up, move every object to the GC's permanent generation (gc.freeze)
    log_location: str = ""  # where the daemon's log goes, in words (status "log")
    sinks_failed_exit_s: float = 60.0  # every sink failing this long without one success -> stop (0 = never)


def _hand_scale(pipeline: Any) -> float | None:
    """The hand scale a pipeline has learnt (glovedrv.estimation.handsize), rounded; None without one."""
    size = getattr(pipeline, "size", None)
    scale = getattr(size, "scale", None)
    return round(float(scale), 4) if isinstance(scale, (int, float)) else None


def warm_pipeline(pipeline: Any) -> None:
    """``pipeline.warm_up()`` (if it has one), then ``prebuild()`` of every strategy that has one.

    A strategy's ``prebuild`` failing is logged and left to its own fallback.
    """
    warm = getattr(pipeline, "warm_up", None)
    if callable(warm):
        warm()
    strategies = getattr(pipeline, "strategies", None) or {}
    if strategies:
        from glovedrv.pipeline import call_strategies

        call_strategies(strategies, "prebuild")


def model_builds() -> list[dict[str, Any]]:
    """The posture-model builds in progress in this process (none when the estimator was never imported)."""
    mod = sys.modules.get("glovedrv.temporal.posture_model")
    return mod.builds_in_progress() if mod is not None else []


def posture_trees() -> dict[str, float | int] | None:
    """The posture k-d trees in memory (None when the estimator was never imported)."""
    mod = sys.modules.get("glovedrv.temporal.posture_model")
    return mod.trees_in_memory() if mod is not None else None


M_MMAP_THRESHOLD = -3  # glibc mallopt parameter
MMAP_THRESHOLD_BYTES = 1 << 20


def map_large_allocations() -> None:
    """glibc: serve every allocation of 1 MiB or more by its own mapping, returned to the system when freed.

    glibc raises that threshold by itself after a large block is freed (up to 32 MiB), so the k-d trees and the
    columns the posture prior builds while streaming (~10 MiB each) then stay in the heap as holes after they are
    replaced: ~35 MiB more RSS on the demo. Per-frame allocations are far smaller. No-op elsewhere."""
    try:
        import ctypes

        ctypes.CDLL(None).mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
    except (OSError, AttributeError):  # not glibc
        pass


def release_memory() -> None:
    """Collect the old pipeline's cycles and hand freed heap pages back to the system (glibc ``malloc_trim``),
    so RSS stays flat over many reloads instead of keeping each old model's pages."""
    gc.collect()
    try:
        import ctypes

        ctypes.CDLL(None).malloc_trim(0)
    except (OSError, AttributeError):  # not glibc: nothing to trim
        pass


class Daemon:
    """The run loop. ``pipeline`` is injected (tests pass a double), or one pipeline per hand in a
    sequence (each frame goes through each, in order); sinks are built, not yet opened."""

    def __init__(self, source: CaptureSource, pipeline: Pipeline | Sequence[Pipeline], sinks: Sequence[Sink], *,
                 ctx: ComponentContext | None = None, config: DaemonConfig = DaemonConfig(),
                 pm: Any = None, reloader: Reloader | None = None) -> None:
        self.source = source
        self.pipelines: list[Pipeline] = list(pipeline) if isinstance(pipeline, (list, tuple)) else [pipeline]
        if not self.pipelines:
            raise ValueError("the daemon needs at least one pipeline")
        self.ctx = ctx
        self.config = config
        self.pm = pm
        self.reloader = reloader
        self.workers = [SinkWorker(s, config.sink_policy) for s in sinks]
        self.slot: LatestSlot[CapturedFrame] = LatestSlot()
        self.capture: CaptureThread | None = None
        self.control: ControlServer | None = None
        self.stop_reason = ""
        self._stop_evt = threading.Event()
        self._actions: list[tuple[str, dict[str, Any], Future]] = []
        self._actions_lock = threading.Lock()
        self._hup = False
        self._busy_since_ns = 0  # when the current pipeline.process call started (0 = idle)
        self._busy_seq = -1
        self._pipeline_abandoned = False
        self._started_ns = 0
        self._froze_gc = False
        self._entered = False
        self.processed = 0
        self.pipeline_errors = 0
        self.last_pipeline_error = ""
        self.reloads = 0
        self._errors_in_row = [0] * len(self.pipelines)  # per hand: consecutive pipeline errors
        self._dropped_base = 0
        self.fps = RateMeter()
        self.pipeline_ms = Window()
        self.pipeline_cpu_ms = Window()  # the pipeline thread's CPU time per frame (less than pipeline_ms when waiting)
        self.wait_ms = Window()  # capture arrival -> pipeline start (hand-off age)
        self.ready_ms = Window()  # capture timestamp -> estimate ready (before the sinks)
        self.stage_ms: dict[str, Window] = {}
        self.observers: list[FrameObserver] = []  # see add_observer
        self.observer_errors = 0

    def add_observer(self, observer: FrameObserver) -> None:
        """Call ``observer(daemon, captured, estimate)`` after every estimate, once its datagrams are out.

        It runs on the pipeline thread before the next frame: it must return quickly (hand the work
        to a thread of its own, as the live preview does). One that raises is logged and skipped.
        """
        self.observers.append(observer)

    @property
    def pipeline(self) -> Pipeline:
        """The first hand's pipeline (the only one with one hand)."""
        return self.pipelines[0]

    @pipeline.setter
    def pipeline(self, value: Pipeline) -> None:
        self.pipelines[0] = value

    def _close_pipelines(self) -> None:
        for p in self.pipelines:
            with contextlib.suppress(Exception):
                p.close()

    # ---------------------------------------------------------------- lifecycle

    def __enter__(self) -> Daemon:
        prestart = getattr(self.source, "prestart", None)  # a source slow to start (a render process) starts now
        try:
            if callable(prestart):
                prestart()
            # before the source opens: a camera would queue stale frames meanwhile, and a paced
            # source would fall behind its clock and then deliver a burst
            self.warm_up()
        except BaseException:
            self._close_pipelines()
            if callable(prestart):
                with contextlib.suppress(Exception):
                    self.source.close()
            raise
        if self._stop_evt.is_set():  # stopped during the warm-up: open nothing, run() returns at once
            if callable(prestart):
                with contextlib.suppress(Exception):
                    self.source.close()
            self._entered = True
            return self
        try:
            self.source.open()
        except BaseException as e:
            self._close_pipelines()
            if isinstance(e, GlovedrvError) or not isinstance(e, Exception):
                raise
            raise CaptureError(f"source {getattr(self.source, 'name', '?')}: open failed: "
                               f"{type(e).__name__}: {e}") from e
        self._entered = True
        try:
            for w in self.workers:
                w.start()
            if self.config.control_path is not None:
                self.control = ControlServer(self.config.control_path, self.handle_control)
                self.control.start()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        self._started_ns = time.monotonic_ns()
        if self.ctx is not None:
            call_lifecycle(self.pm, "glovedrv_profile_loaded", ctx=self.ctx, reason="start")
            call_lifecycle(self.pm, "glovedrv_startup", ctx=self.ctx)
        return self

    def warm_up(self) -> float:
        """Make the pipeline ready before the first frame; returns the seconds it took.

        Strategies with a ``warm_up()`` (the posture prior loads its model) and a ``prebuild()``
        (its k-d trees, ~4 s of CPU) otherwise do that work on a background thread while the
        stream runs, which doubled the latency of the first seconds (tools/bench_daemon.py). At
        most ``config.warm_up_s`` is waited for (a first run may build a model from scratch: that
        goes on in the background). Then, with ``config.freeze_gc``, everything allocated so far
        (profiles, tables, models, trees) is moved out of the garbage collector's sight
        (``gc.freeze``), so the collections during streaming only walk per-frame objects.
        """
        budget = self.config.warm_up_s
        t0 = time.monotonic()
        if budget > 0 and not self._stop_evt.is_set():
            log.info("warming up the pipeline (at most %.0f s)", budget)
            done = threading.Event()
            pipelines = list(self.pipelines)

            def work() -> None:
                try:
                    for pipeline in pipelines:
                        warm_pipeline(pipeline)
                except Exception as e:  # noqa: BLE001 - the pipeline still runs, only less ready
                    log.error("pipeline warm-up failed: %s: %s", type(e).__name__, e)
                finally:
                    done.set()

            threading.Thread(target=work, name="glovedrv-warm-up", daemon=True).start()
            end = t0 + budget
            # a stop (a signal, the control socket) ends the wait at once; closing the pipeline then stops the build;
            # a model being built (a new profile: ~30 s) is not waited for either
            building: list[dict[str, Any]] = []
            while not done.wait(0.05) and not self._stop_evt.is_set() and time.monotonic() < end:
                building = model_builds()
                if building:
                    break
            if self._stop_evt.is_set() and not done.is_set():
                log.info("stopped during the warm-up")
                return time.monotonic() - t0
            if building and not done.is_set():
                log.warning("streaming now while the posture model for %s is built in the background (progress in "
                            "`glovedrv status` and this log); hidden fingers use the tables' estimate until it is "
                            "ready", ", ".join(str(b["profile"]) for b in building))
            elif not done.is_set():
                log.warning("the pipeline is not ready after %.0f s (building a model?): streaming now; "
                            "hidden fingers use fallbacks until it is", budget)
        took = time.monotonic() - t0
        if took > 0.5:
            log.info("pipeline ready in %.1f s", took)
        if self.config.freeze_gc and not self._froze_gc:
            gc.collect()
            gc.freeze()
            self._froze_gc = True
        return took

    def __exit__(self, *exc: object) -> None:
        if not self._entered:
            return
        self._entered = False
        if not self.stop_reason:
            self.stop_reason = "error" if exc and exc[0] is not None else "closed"
        if self.control is not None:
            self.control.stop()
        self._stop_capture()
        for w in self.workers:
            w.stop()
        if not self._pipeline_abandoned:  # closing a pipeline another thread is inside would race it
            self._close_pipelines()
        try:
            self.source.close()
        except Exception as e:  # noqa: BLE001
            log.warning("source %s: close raised %s", getattr(self.source, "name", "?"), e)
        self._fail_pending_actions("daemon stopped")
        if self._started_ns:  # not when stopped during the warm-up: nothing had started
            call_lifecycle(self.pm, "glovedrv_shutdown", reason=self.stop_reason)
        if self._froze_gc:  # hand the start-up objects back to the collector (a process may run daemons in turn)
            self._froze_gc = False
            gc.unfreeze()
        log.info("stopped (%s) after %d estimates", self.stop_reason, self.processed)

    def _start_capture(self) -> None:
        self.capture = CaptureThread(self.source, self.slot)
        self.capture.start()

    def _stop_capture(self) -> None:
        if self.capture is not None:
            self.capture.stop()
            self.capture.join(2.0)
            if self.capture.is_alive():
                log.warning("capture thread for %s did not stop within 2 s (blocked in read)", self.source.name)

    def stop(self, reason: str = "stopped") -> None:
        """Ask the loop to stop (thread- and signal-safe); the first reason given is kept."""
        if not self.stop_reason:
            self.stop_reason = reason
        self._stop_evt.set()

    @contextlib.contextmanager
    def signal_handlers(self) -> Iterator[None]:
        """SIGINT/SIGTERM stop the daemon (a second SIGINT aborts); SIGHUP reloads the profile."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return

        def on_stop(signum: int, _frame: Any) -> None:
            if self._stop_evt.is_set() and signum == signal.SIGINT:
                raise KeyboardInterrupt
            self.stop(f"signal {signal.Signals(signum).name}")

        def on_hup(_signum: int, _frame: Any) -> None:
            self._hup = True  # no locks in a signal handler: the loop turns this into a reload

        old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
        signal.signal(signal.SIGINT, on_stop)
        signal.signal(signal.SIGTERM, on_stop)
        signal.signal(signal.SIGHUP, on_hup)
        try:
            yield
        finally:
            for s, h in old.items():
                signal.signal(s, h)

    # ---------------------------------------------------------------- the loop

    def run(self) -> str:
        """Process frames until a stop condition; returns the stop reason.

        The frames are processed on a ``glovedrv-pipeline`` thread; the calling thread
        (the main thread under ``glovedrv run``) only supervises: signals, ``--duration``,
        the statistics line, and a watchdog that logs a pipeline call running over
        ``stall_warn_s``. On stop it waits ``pipeline_stop_timeout_s`` for the current
        frame, then abandons a stuck pipeline so shutdown (sinks, source) still happens.
        """
        if not self._entered:
            raise RuntimeError("use the Daemon as a context manager: `with Daemon(...) as d: d.run()`")
        cfg = self.config
        if self.capture is None and not self._stop_evt.is_set():
            self._start_capture()  # started here, not in __enter__, so frame 0 does not wait for run()
        loop = threading.Thread(target=self._loop, name="glovedrv-pipeline", daemon=True)
        loop.start()
        next_stats = self._started_ns + int(cfg.stats_interval_s * 1e9) if cfg.stats_interval_s > 0 else None
        deadline = self._started_ns + int(cfg.duration_s * 1e9) if cfg.duration_s else None
        warned_for = -1
        while not self._stop_evt.wait(0.05):
            now = time.monotonic_ns()
            if deadline is not None and now >= deadline:
                self.stop("duration")
            if next_stats is not None and now >= next_stats:
                log.info("%s", self.stats_line())
                next_stats = now + int(cfg.stats_interval_s * 1e9)
            if self._all_sinks_failed_for(now) > cfg.sinks_failed_exit_s > 0:
                log.error("every sink has failed for over %g s (%s); stopping: check the --sink addresses and "
                          "devices", cfg.sinks_failed_exit_s,
                          "; ".join(f"{w.name}: {w.last_error}" for w in self.workers))
                self.stop("sinks failed")
            busy = self._busy_since_ns
            if busy and (now - busy) / 1e9 > cfg.stall_warn_s and warned_for != self._busy_seq:
                warned_for = self._busy_seq
                log.warning("pipeline: frame %d has been processing for %.1f s (output stalls meanwhile)",
                            self._busy_seq, (now - busy) / 1e9)
        loop.join(cfg.pipeline_stop_timeout_s)
        if loop.is_alive():
            self._pipeline_abandoned = True
            log.error("pipeline: still busy with frame %d %.1f s after the stop request; abandoned so the "
                      "daemon can shut down", self._busy_seq, cfg.pipeline_stop_timeout_s)
        return self.stop_reason

    def _all_sinks_failed_for(self, now_ns: int) -> float:
        """Seconds since the last of the sinks started failing, when every sink is failing now; else 0."""
        since = [w.failing_since_ns for w in self.workers]
        if not since or not all(since):
            return 0.0
        return (now_ns - max(since)) / 1e9

    def _loop(self) -> None:
        cfg = self.config
        try:
            while not self._stop_evt.is_set():
                self._run_actions()
                item = self.slot.take(0.05)
                if item is not None:
                    if self._stop_evt.is_set():
                        break
                    self._process(item)
                    if cfg.frames and self.processed >= cfg.frames:
                        self.stop("frames")
                elif self.capture is not None and self.capture.finished.is_set() and not len(self.slot):
                    self.stop("source failed" if self.capture.failed else "source ended")
        except Exception as e:  # noqa: BLE001 - a daemon bug: stop cleanly and say why
            log.exception("daemon loop failed")
            self.stop(f"error: {type(e).__name__}: {e}")

    def _process(self, item: CapturedFrame) -> None:
        t0 = time.monotonic_ns()
        self.wait_ms.add((t0 - item.arrival_ns) / 1e6)
        self._busy_seq = item.frame.seq
        self._busy_since_ns = t0
        c0 = time.thread_time_ns()
        t1 = c1 = 0
        timings: dict[str, float] = {}
        afters: list[Callable[[], None]] = []
        outs: list[Estimate] = []  # each hand's estimate, as sent
        try:
            for i, pipeline in enumerate(self.pipelines):  # one per hand
                after = getattr(pipeline, "after_frame", None)
                est = self._estimate(i, pipeline, item, after is not None)
                if est is None:
                    continue
                t1 = time.monotonic_ns()
                c1 = time.thread_time_ns()
                out = dataclasses.replace(est, timestamp_ns=item.capture_ns)
                for w in self.workers:
                    w.submit(out)
                outs.append(out)
                timings.update(est.timings_ms if i == 0 else {f"{est.hand}.{k}": v for k, v in est.timings_ms.items()})
                if after is not None:
                    afters.append(after)
        finally:
            self._busy_since_ns = 0
        if not t1:  # every hand's pipeline raised: the frame is skipped
            return
        for after in afters:  # the next frame's preparation, once this frame's datagrams are out
            ta = time.monotonic_ns()
            try:
                after()
            except Exception as e:  # noqa: BLE001 - same isolation as process()
                log.error("pipeline after_frame raised on frame %d: %s: %s", item.frame.seq, type(e).__name__, e)
            timings["after_frame"] = timings.get("after_frame", 0.0) + (time.monotonic_ns() - ta) / 1e6
        self.processed += 1
        self.fps.tick(t1)
        self.pipeline_ms.add((t1 - t0) / 1e6)
        self.pipeline_cpu_ms.add((c1 - c0) / 1e6)
        self.ready_ms.add((t1 - item.capture_ns) / 1e6)
        for k, v in timings.items():
            win = self.stage_ms.get(k)
            if win is None:
                win = self.stage_ms[k] = Window()
            win.add(v)
        for out in outs:  # (with two hands, the observers see each hand's estimate)
            for obs in self.observers:
                try:
                    obs(self, item, out)
                except Exception as e:  # noqa: BLE001 - an observer's bug must not stop the stream
                    self.observer_errors += 1
                    if self.observer_errors == 1 or self.observer_errors % 100 == 0:
                        log.error("frame observer %r raised on frame %d (%d so far): %s: %s", obs, item.frame.seq,
                                  self.observer_errors, type(e).__name__, e)

    def _estimate(self, i: int, pipeline: Pipeline, item: CapturedFrame, defer: bool) -> Estimate | None:
        """Hand ``i``'s estimate of the frame, or None when its pipeline raised (counted, logged, reset after
        ``pipeline_reset_after`` errors in a row)."""
        try:
            est = pipeline.process(item.frame, defer_after_frame=True) if defer else \
                pipeline.process(item.frame)
        except Exception as e:  # noqa: BLE001 - a component raising per frame must not stop the stream
            self.pipeline_errors += 1
            self._errors_in_row[i] += 1
            self.last_pipeline_error = f"{type(e).__name__}: {e}".splitlines()[0]
            if self._errors_in_row[i] == 1 or self.pipeline_errors % 100 == 0:
                log.error("pipeline raised on frame %d (%d errors so far; frame skipped): %s",
                          item.frame.seq, self.pipeline_errors, self.last_pipeline_error,
                          exc_info=log.isEnabledFor(logging.DEBUG))
            if self._errors_in_row[i] == self.config.pipeline_reset_after:
                with contextlib.suppress(Exception):
                    pipeline.reset()
            return None
        self._errors_in_row[i] = 0
        return est

    # ---------------------------------------------------------------- control

    def request(self, cmd: str, args: dict[str, Any]) -> Future:
        """Queue a ``reload``/``switch`` action for the pipeline thread (between frames); returns its Future."""
        fut: Future = Future()
        with self._actions_lock:
            self._actions.append((cmd, args, fut))
        return fut

    def _run_actions(self) -> None:
        if self._hup:
            self._hup = False
            self.request("reload", {})
        if not self._actions:
            return
        with self._actions_lock:
            actions, self._actions = self._actions, []
        for cmd, args, fut in actions:
            try:
                fut.set_result(self._do_reload(cmd, args.get("profile"), args.get("camera")))
            except Exception as e:  # noqa: BLE001
                fut.set_result({"ok": False, "error": f"{type(e).__name__}: {e}"})

    def _fail_pending_actions(self, why: str) -> None:
        with self._actions_lock:
            actions, self._actions = self._actions, []
        for _cmd, _args, fut in actions:
            fut.set_result({"ok": False, "error": why})

    def _do_reload(self, cmd: str, profile: str | None, camera: str | None) -> dict[str, Any]:
        self._restart_disabled_sinks()
        if self.reloader is None:
            return {"ok": False, "error": "this daemon was started without a profile loader"}
        try:
            comps = self.reloader(profile, camera)
        except Exception as e:  # noqa: BLE001 - a broken profile keeps the old one
            msg = str(e) if isinstance(e, GlovedrvError) else clip(f"{type(e).__name__}: {e}")
            log.error("%s failed, keeping the current profile: %s", cmd, msg)
            return {"ok": False, "error": msg}
        if comps.pipeline is self.pipeline and comps.source is None:  # the same profiles: nothing to rebuild
            log.info("%s: profile %s, camera %s unchanged", cmd, comps.ctx.hand.name, comps.ctx.camera.name)
            return {"ok": True, "profile": comps.ctx.hand.name, "camera": comps.ctx.camera.name, "unchanged": True}
        old, self.pipelines = self.pipelines, [comps.pipeline, *comps.others]
        self._errors_in_row = [0] * len(self.pipelines)
        self.ctx = comps.ctx
        for p in old:
            with contextlib.suppress(Exception):
                p.close()  # also cancels what it still builds in the background (a posture model)
        del old
        release_memory()
        if comps.source is not None:
            self._swap_source(comps.source)
        self.reloads += 1
        reason = "switch" if cmd == "switch" else "reload"
        log.info("%s: profile %s, camera %s", reason, comps.ctx.hand.name, comps.ctx.camera.name)
        call_lifecycle(self.pm, "glovedrv_profile_loaded", ctx=comps.ctx, reason=reason)
        return {"ok": True, "profile": comps.ctx.hand.name, "camera": comps.ctx.camera.name}

    def _swap_source(self, new: CaptureSource) -> None:
        self._stop_capture()
        self._dropped_base += self.slot.dropped
        old = self.source
        with contextlib.suppress(Exception):
            old.close()
        try:
            new.open()
        except Exception as e:  # noqa: BLE001
            log.error("new source %s failed to open (%s); reopening %s", getattr(new, "name", "?"), e, old.name)
            old.open()
            new = old
        self.source = new
        self.slot = LatestSlot()
        self._start_capture()

    def _restart_disabled_sinks(self) -> None:
        for i, w in enumerate(self.workers):
            if w.state == "disabled":
                w.stop()
                nw = SinkWorker(w.sink, self.config.sink_policy)
                nw.start()
                self.workers[i] = nw
                log.info("sink %s re-enabled", w.name)

    def handle_control(self, req: dict[str, Any]) -> dict[str, Any]:
        """Answer one control request (called on the control thread)."""
        cmd = req.get("cmd")
        if cmd == "status":
            return {"ok": True, "status": self.status()}
        if cmd == "stop":
            self.stop("control stop")
            return {"ok": True}
        if cmd in ("reload", "switch"):
            args = {k: req.get(k) for k in ("profile", "camera")}
            if cmd == "switch" and not any(args.values()):
                return {"ok": False, "error": 'switch needs "profile" and/or "camera"'}
            fut = self.request(cmd, args if cmd == "switch" else {})
            try:
                return fut.result(timeout=10.0)
            except TimeoutError:
                return {"ok": False, "error": "the daemon did not apply the request within 10 s"}
        return {"ok": False, "error": f"unknown command {cmd!r} (status, reload, switch, stop)"}

    # ---------------------------------------------------------------- statistics

    def status(self) -> dict[str, Any]:
        now = time.monotonic_ns()
        cap = self.capture
        src: dict[str, Any] = {"name": getattr(self.source, "name", "?")}
        with contextlib.suppress(Exception):
            src["state"] = self.source.state.value
        if cap is not None:
            src.update(frames=cap.frames, fps=round(cap.fps.rate(now), 2), errors=cap.errors,
                       dropped=self._dropped_base + self.slot.dropped, last_error=cap.last_error,
                       read_ms=cap.read_ms.summary())
        ctx = self.ctx
        return {
            "version": glovedrv.__version__, "pid": os.getpid(),
            "uptime_s": round((now - self._started_ns) / 1e9, 3) if self._started_ns else 0.0,
            "running": not self._stop_evt.is_set(), "stop_reason": self.stop_reason,
            "profile": ctx.hand.name if ctx is not None else None,
            "camera": ctx.camera.name if ctx is not None else None,
            "reloads": self.reloads,
            "source": src,
            "pipeline": {"estimates": self.processed, "fps": round(self.fps.rate(now), 2),
                         "errors": self.pipeline_errors, "last_error": self.last_pipeline_error,
                         "ms": self.pipeline_ms.summary(), "cpu_ms": self.pipeline_cpu_ms.summary(),
                         "wait_ms": self.wait_ms.summary(),
                         "stages_ms": {k: w.summary() for k, w in dict(self.stage_ms).items()},
                         "hand_scale": [_hand_scale(p) for p in self.pipelines]},
            "ready_latency_ms": self.ready_ms.summary(),
            "sinks": [w.status() for w in self.workers],
            "log": self.config.log_location,
            "model_builds": model_builds(),
            "posture_trees": posture_trees(),
            "threads": thread_census(),
        }

    def stats_line(self) -> str:
        now = time.monotonic_ns()
        cap = self.capture
        cap_fps = cap.fps.rate(now) if cap is not None else 0.0
        dropped = self._dropped_base + self.slot.dropped
        p = self.pipeline_ms.summary()
        parts = [f"{self.fps.rate(now):.1f} fps (capture {cap_fps:.1f}, dropped {dropped})",
                 f"pipeline p50 {p['p50']:.2f} ms" if p else "pipeline -"]
        if self.pipeline_errors:
            parts.append(f"{self.pipeline_errors} pipeline errors")
        for w in self.workers:
            lat = w.latency_ms.summary()
            lat_s = f" latency p50 {lat['p50']:.2f}/p99 {lat['p99']:.2f} ms" if lat else ""
            held = f" ({w.held_back} not written: rate cap or device busy)" if w.held_back else ""
            parts.append(f"{w.name} {w.state} {w.sent} sent{held}{lat_s}")
        return "; ".join(parts)
