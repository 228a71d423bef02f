"""The per-frame estimation pipeline: frame -> front end -> strategies + combiner -> output stage.

``build_pipeline(ctx, registry)`` is what ``glovedrv run`` and ``glovedrv estimate``
use, so both go through the same code. The parts come from the plugin registry:

- the feature extractor named ``ctx.settings["extractor"]`` (default ``"default"``);
- every registered occlusion strategy, each wrapped so a strategy that raises is
  logged with its name, skipped for that frame (the combiner moves on to the next
  strategy) and disabled after ``MAX_STRATEGY_FAILURES`` consecutive failures;
- the combiner: :class:`glovedrv.temporal.combiner.TemporalCombiner` with the policy
  ``ctx.settings["policy"]`` (``best`` by default, ``thesis`` for the
  thesis-faithful combination);
- the table set for the hand profile (:func:`glovedrv.estimation.estimator.find_tables`);
- the output stage (hold / no hand, One Euro filter, sanitising):
  :class:`glovedrv.temporal.hold.OutputStage`;
- cut detection (:mod:`glovedrv.temporal.cuts`, ``ctx.settings["cuts"]``: true by default, false,
  or a mapping of thresholds): a frame that cannot follow the previous one (unrelated stills in a
  folder, a video cut, the hand back elsewhere) restarts the history, the strategies' memory and
  the output filter; ``ctx.settings["independent"]`` (``glovedrv estimate --independent``) restarts
  everything before every frame.

A frame the front end cannot process, or one without the back-of-hand marker,
goes to the output stage as "no hand" (the last pose is held, then "no hand").
Whatever comes in, what comes out is finite and within the profile's limits.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

from glovedrv.errors import PluginError
from glovedrv.estimation.estimator import Estimator, find_tables
from glovedrv.estimation.strategy import EstimationContext, FingerAnswer, OcclusionStrategy, call_strategies
from glovedrv.hookspecs import ComponentContext
from glovedrv.interfaces import FeatureExtractor
from glovedrv.temporal.cuts import CutDetector, CutSettings
from glovedrv.temporal.hold import OutputStage
from glovedrv.types import Estimate, Features, Frame

log = logging.getLogger(__name__)

MAX_STRATEGY_FAILURES = 20  # consecutive per-frame failures before a strategy is disabled


class IsolatedStrategy:
    """Wraps a strategy: exceptions are logged (once per streak) and answered with "nothing"."""

    def __init__(self, inner: OcclusionStrategy, name: str) -> None:
        self.inner = inner
        self.name = name
        self.failures = 0
        self.disabled = False

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        if self.disabled:
            return {}
        try:
            out = self.inner.estimate(ctx, fingers)
        except Exception as e:  # noqa: BLE001 - isolate a plugin's bug from the stream
            self.failures += 1
            if self.failures == 1:
                log.error("occlusion strategy %r failed: %s: %s (skipped this frame; further failures "
                          "are counted)", self.name, type(e).__name__, e)
            if self.failures >= MAX_STRATEGY_FAILURES:
                self.disabled = True
                log.error("occlusion strategy %r disabled after %d consecutive failures", self.name,
                          self.failures)
            return {}
        self.failures = 0
        return out

    def reset(self) -> None:
        try:
            self.inner.reset()
        except Exception as e:  # noqa: BLE001
            log.error("occlusion strategy %r failed to reset: %s", self.name, e)


def build_strategies(ctx: ComponentContext, factories: Mapping[str, Any]) -> dict[str, OcclusionStrategy]:
    """Instantiate every registered strategy; one whose factory raises is logged and left out."""
    out: dict[str, OcclusionStrategy] = {}
    for name, factory in factories.items():
        try:
            out[name] = IsolatedStrategy(factory(ctx), name)
        except Exception as e:  # noqa: BLE001
            log.error("occlusion strategy %r could not be built: %s: %s (left out)", name, type(e).__name__, e)
    return out


def make_combiner(policy: str) -> Any:
    from glovedrv.temporal.combiner import BEST_POLICY, THESIS_POLICY, TemporalCombiner

    policies = {"best": BEST_POLICY, "thesis": THESIS_POLICY}
    if policy not in policies:
        raise PluginError(f"unknown combiner policy {policy!r} (choose {', '.join(policies)})")
    return TemporalCombiner(policies[policy])


class EstimationPipeline:
    """Frame -> Estimate. One per stream; not thread-safe (the daemon calls it from one thread)."""

    def __init__(self, ctx: ComponentContext, extractor: FeatureExtractor,
                 strategies: Mapping[str, OcclusionStrategy], *, policy: str = "best",
                 tables: Any = None, find: bool = True) -> None:
        self.ctx = ctx
        self.extractor = extractor
        if tables is None and find:
            tables = find_tables(ctx.hand, ctx.settings.get("tables"))
        self.estimator = Estimator(ctx.hand, ctx.camera, strategies, make_combiner(policy), tables=tables,
                                   settings=ctx.settings)
        self.output = OutputStage(ctx.hand, filtering=ctx.settings.get("filter"))
        self.cuts = CutDetector(CutSettings.from_value(ctx.settings.get("cuts")))
        self.independent = bool(ctx.settings.get("independent", False))  # every frame on its own
        self.cut_count = 0
        self.frontend_failures = 0
        self.last_features: Features | None = None  # what the front end saw in the last processed frame

    def features(self, frame: Frame) -> Features | None:
        try:
            return self.extractor.extract(frame)
        except Exception as e:  # noqa: BLE001 - a bad frame must not end the stream
            self.frontend_failures += 1
            if self.frontend_failures == 1 or self.frontend_failures % 100 == 0:
                log.error("front end %r failed on frame %d: %s: %s (treated as no hand; %d so far)",
                          getattr(self.extractor, "name", "?"), frame.seq, type(e).__name__, e,
                          self.frontend_failures)
            return None

    def process(self, frame: Frame, *, defer_after_frame: bool = False) -> Estimate:
        """The estimate for ``frame``. ``defer_after_frame``: leave :meth:`after_frame` to the caller (the
        daemon runs it once the frame's datagrams are out); by default it runs here, so batch use and the
        daemon go through the same code."""
        t0 = time.perf_counter()
        if self.independent:
            self.reset()
        feats = self.last_features = self.features(frame)
        if feats is not None:
            reason = self.cuts.check(feats)
            if reason is not None:
                self.forget_motion(reason, frame.seq)
        t1 = time.perf_counter()
        est = None
        if feats is not None and feats.marker is not None:
            est = self.estimator.estimate(feats)
        t2 = time.perf_counter()
        out = self.output.process(est, seq=frame.seq, timestamp_ns=frame.timestamp_ns)
        t3 = time.perf_counter()
        timings = dict(feats.timings_ms) if feats is not None else {}
        timings.update(frontend=(t1 - t0) * 1e3, estimate=(t2 - t1) * 1e3, output=(t3 - t2) * 1e3)
        if not defer_after_frame:
            self.after_frame()
        return replace(out, timings_ms=timings)

    def after_frame(self) -> None:
        """Work for the next frame that this frame's output does not wait for: every strategy's optional
        ``after_frame(history)`` (history ingest, caches keyed by this frame). Answers are the same whether
        or not it runs (the strategies' contract, glovedrv.estimation.strategy); the daemon runs it after
        the frame's datagrams were sent, off the latency path."""
        self.estimator.after_frame()

    def warm_up(self) -> None:
        """Make every strategy ready now (those with a ``warm_up()`` method, e.g. the posture prior's model).

        For batch use, where results must not depend on a background load's progress; a strategy whose
        warm-up fails is logged and keeps its own fallback.
        """
        call_strategies(self.estimator.strategies, "warm_up")

    def forget_motion(self, reason: str = "", seq: int | None = None) -> None:
        """A cut (glovedrv.temporal.cuts): drop what assumes continuity -- the estimate history, the
        strategies' and the combiner's per-finger memory, the output filter -- and keep what holds for
        the same hand and camera (the combiner's learnt hand scale, the front end's background)."""
        self.cut_count += 1
        log.debug("cut before frame %s (%s): temporal state restarted", seq, reason)
        self.estimator.forget_motion()
        self.output.filter.reset()

    def reset(self) -> None:
        self.cuts.reset()
        for part in (self.extractor, self.estimator, self.output):
            try:
                part.reset()
            except Exception as e:  # noqa: BLE001
                log.error("reset of %s failed: %s", type(part).__name__, e)

    def close(self) -> None:
        """Release the front end and stop what the strategies still do in the background (a model build)."""
        call_strategies(self.estimator.strategies, "close")
        close = getattr(self.extractor, "close", None)
        if callable(close):
            close()


OPENCV_THREADS = 1  # per-frame work is small: OpenCV's worker pool costs CPU and buys no latency


def build_pipeline(ctx: ComponentContext, registry: Any) -> EstimationPipeline:
    """The pipeline for ``ctx`` from the plugins in ``registry`` (a :class:`glovedrv.plugins.Registry`).

    Sets OpenCV's thread count for the process (``ctx.settings["opencv_threads"]``, default 1):
    with the default pool (one thread per core) a 640x480 frame took the same time but twice the
    CPU (tools/bench_daemon.py).
    """
    import cv2

    cv2.setNumThreads(int(ctx.settings.get("opencv_threads", OPENCV_THREADS)))
    name = str(ctx.settings.get("extractor", "default"))
    factory = registry.extractors.get(name)
    if factory is None:
        known = ", ".join(sorted(registry.extractors)) or "none"
        raise PluginError(f"no feature extractor named {name!r} is registered (available: {known})")
    extractor = factory(ctx)
    strategies = build_strategies(ctx, registry.strategies)
    if not strategies:
        raise PluginError("no occlusion strategy is registered: every finger would be held")
    return EstimationPipeline(ctx, extractor, strategies, policy=str(ctx.settings.get("policy", "best")))
