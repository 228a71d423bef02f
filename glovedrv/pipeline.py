"""The per-frame estimation pipeline, the one path from a frame to an estimate.

    frame -> front end (features) -> combiner + strategies (answers) -> clamp -> output stage -> Estimate

``build_pipeline(ctx, registry)`` is what ``glovedrv run``, ``glovedrv estimate`` and the benchmarks
use. Every part comes from the plugin registry (:func:`glovedrv.plugins.collect`):

- the feature extractor named by the ``extractor`` setting (hook ``glovedrv_register_feature_extractors``);
- every registered occlusion strategy (``glovedrv_register_occlusion_strategies``), each wrapped so a
  strategy that raises is logged with its name, skipped for that frame (the combiner moves on to the
  next strategy) and disabled after ``MAX_STRATEGY_FAILURES`` consecutive failures;
- the combiner policy named by the ``policy`` setting, else by the hand profile's ``policy`` key, else
  ``best`` (:func:`policy_name`; hook ``glovedrv_register_policies``): a
  :class:`~glovedrv.temporal.combiner.CombinerPolicy` (run by the temporal combiner) or a factory
  of a whole :class:`~glovedrv.estimation.strategy.Combiner`;
- the table set for the hand profile (:func:`glovedrv.estimation.tables.find_tables`);
- the output stage (hold / no hand, One Euro filter, sanitising): :class:`glovedrv.temporal.hold.OutputStage`;
- cut detection (:mod:`glovedrv.temporal.cuts`): a frame that cannot follow the previous one restarts
  the history, the strategies' memory and the output filter; the ``independent`` setting restarts
  everything before every frame.

The combiner's answers are clamped to the profile's limits once, in :meth:`EstimationPipeline.estimate_features`
(:class:`glovedrv.limits.JointLimits`); a finger no strategy answered is held. A frame the front end
cannot process, or one without the back-of-hand marker, goes to the output stage as "no hand" (the
last pose is held, then "no hand"). Whatever comes in, what comes out is finite and within the limits.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from glovedrv.errors import PluginError
from glovedrv.estimation.handsize import HandSize
from glovedrv.estimation.strategy import Combiner, EstimationContext, FingerAnswer, OcclusionStrategy, call_strategies
from glovedrv.estimation.tables import TableSet, find_tables
from glovedrv.hookspecs import ComponentContext
from glovedrv.interfaces import FeatureExtractor
from glovedrv.joints import FINGERS
from glovedrv.kinematics import HandGeometry
from glovedrv.limits import JointLimits
from glovedrv.pose import WristPose
from glovedrv.temporal.cuts import CutDetector, CutSettings
from glovedrv.temporal.hold import OutputStage
from glovedrv.temporal.util import fast_replace
from glovedrv.types import Estimate, Features, FingerState, Frame, MarkerPose

log = logging.getLogger(__name__)

MAX_STRATEGY_FAILURES = 20  # consecutive per-frame failures before a strategy is disabled
HISTORY_FRAMES = 30  # estimates kept for the strategies (continuation needs the recent past)


class IsolatedStrategy:
    """Wraps a strategy: exceptions are logged (once per streak) and answered with "nothing"."""

    def __init__(self, inner: OcclusionStrategy, name: str) -> None:
        self.inner = inner
        self.name = name
        self.third_party = False  # registered by a plugin that is not one of glovedrv.plugins.DEFAULT_PLUGINS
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


def build_strategies(ctx: ComponentContext, registry: Any) -> dict[str, OcclusionStrategy]:
    """Instantiate every registered strategy; one whose factory raises is logged and left out.

    Each is wrapped in :class:`IsolatedStrategy`, marked ``third_party`` unless a built-in plugin registered
    it (the temporal combiner tries third-party strategies first for hidden fingers)."""
    from glovedrv.plugins import DEFAULT_PLUGINS

    out: dict[str, OcclusionStrategy] = {}
    for name, factory in registry.strategies.items():
        try:
            wrapped = IsolatedStrategy(factory(ctx), name)
        except Exception as e:  # noqa: BLE001
            log.error("occlusion strategy %r could not be built: %s: %s (left out)", name, type(e).__name__, e)
            continue
        wrapped.third_party = registry.provided_by.get(("strategy", name)) not in DEFAULT_PLUGINS
        out[name] = wrapped
    return out


DEFAULT_POLICY = "best"


def policy_name(ctx: ComponentContext) -> str:
    """The combiner policy a pipeline for ``ctx`` runs: the ``policy`` setting (``--policy``), else the hand
    profile's ``policy`` key, else :data:`DEFAULT_POLICY`."""
    return ctx.settings.policy or ctx.hand.policy or DEFAULT_POLICY


def build_combiner(ctx: ComponentContext, registry: Any, name: str | None = None) -> Combiner:
    """The combiner of the policy registered as ``name`` (default :func:`policy_name`): a CombinerPolicy
    or a factory ``(ctx) -> Combiner``."""
    from glovedrv.temporal.combiner import CombinerPolicy, TemporalCombiner

    if name is None:
        name = policy_name(ctx)
    policy = registry.policies.get(name)
    if policy is None:
        known = ", ".join(sorted(registry.policies)) or "none (no policy plugin loaded)"
        where = "setting policy" if ctx.settings.policy else f"hand profile {ctx.hand.name!r}: key policy"
        raise PluginError(f"{where}: unknown combiner policy {name!r} (available: {known})")
    if isinstance(policy, CombinerPolicy):
        return TemporalCombiner(policy)
    return policy(ctx)  # type: ignore[no-any-return]


class EstimationPipeline:
    """Frame -> Estimate. One per stream; not thread-safe (the daemon calls it from one thread).

    Owns the per-stream state: the estimate history the strategies read, the strategies' and the
    combiner's memory, the output filter and the cut detector.
    """

    def __init__(self, ctx: ComponentContext, extractor: FeatureExtractor,
                 strategies: Mapping[str, OcclusionStrategy], combiner: Combiner, *,
                 tables: TableSet | None = None, find: bool = True, history_frames: int = HISTORY_FRAMES) -> None:
        self.ctx = ctx
        self.hand, self.camera = ctx.hand, ctx.camera
        self.extractor = extractor
        self.strategies: dict[str, OcclusionStrategy] = dict(strategies)
        self.combiner = combiner
        if tables is None and find:
            tables = find_tables(ctx.hand, ctx.settings.tables)
        self.tables = tables
        if tables is None:
            log.warning("no table set for hand profile %r: the table strategies cannot answer, so hidden fingers "
                        "come from the posture prior or the temporal strategies where the policy has them, else "
                        "are held (build a set, about a minute: glovedrv tables build --profile %s)",
                        ctx.hand.name, ctx.hand.name)
        self.geom = HandGeometry.from_profile(ctx.hand)
        self.limits = JointLimits.from_profile(ctx.hand)
        self.size = online_size(ctx)  # the hand's learnt scale against the profile (None: off)
        self.history: deque[Estimate] = deque(maxlen=history_frames)
        self._after: dict[str, OcclusionStrategy] | None = None  # who gets after_frame (first call decides)
        self.output = OutputStage(ctx.hand, filtering=ctx.settings.filter)
        self.cuts = CutDetector(CutSettings.from_value(ctx.settings.cuts))
        self.independent = ctx.settings.independent  # every frame on its own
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
        daemon runs it once the frame's datagrams are out); by default it runs here."""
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
            est = self.estimate_features(feats)
        t2 = time.perf_counter()
        out = self.output.process(est, seq=frame.seq, timestamp_ns=frame.timestamp_ns)
        t3 = time.perf_counter()
        timings = dict(feats.timings_ms) if feats is not None else {}
        timings.update(frontend=(t1 - t0) * 1e3, estimate=(t2 - t1) * 1e3, output=(t3 - t2) * 1e3)
        if not defer_after_frame:
            self.after_frame()
        return replace(out, timings_ms=timings)

    def context(self, features: Features, wrist: WristPose | None = None) -> EstimationContext:
        """The base context a combiner gets for ``features`` (no answers yet)."""
        if wrist is None and features.marker is not None:
            wrist = features.marker.wrist()
        return EstimationContext(features, self.hand, self.geom, self.camera, {}, tuple(self.history),
                                 self.tables, self.ctx.settings, wrist, strategies=self.strategies)

    def estimate_features(self, features: Features) -> Estimate:
        """One frame's features -> the combined, clamped estimate (before the output stage); appended to
        the history. The estimation step of :meth:`process`, for callers that have features already."""
        t0 = time.perf_counter()
        m = features.marker
        wrist = seen = marker_wrist(m) if m is not None else None
        if self.size is not None and m is not None:  # the strategies see the profile's hand (handsize.py)
            self.size.observe(features)
            features = self.size.apply(features)
            if features.marker is not m:
                wrist = marker_wrist(features.marker)  # type: ignore[arg-type]
        answers = self.combiner.combine(self.context(features, wrist), self.strategies)
        rows = []
        states: dict[str, FingerState] = {}
        vis = features.tip_visible.tolist()
        rest = None
        for i, f in enumerate(FINGERS):
            a = answers.get(i)
            if a is None:  # a combiner that left a finger out: hold it
                if rest is None:
                    rest = self.history[-1].angles_deg if self.history else np.zeros((5, 4))
                rows.append(rest[i].tolist())
                states[f] = FingerState(bool(vis[i]), "hold", 0.0)
            else:
                rows.append(np.asarray(a.angles_deg, dtype=float).tolist())
                c = float(a.confidence)
                states[f] = FingerState(bool(vis[i]), a.source, 0.0 if c < 0.0 else (1.0 if c > 1.0 else c))
        angles = np.array(self.limits.clamp_rows(rows))  # the frame's one clamp (NaN -> lower limit)
        est = Estimate(seq=features.seq, timestamp_ns=features.timestamp_ns, hand=self.hand.hand,
                       angles_deg=angles, wrist=wrist, fingers=states,
                       hand_present=m is not None or bool(self.history),
                       timings_ms={"estimate": (time.perf_counter() - t0) * 1e3})
        self.history.append(est)  # the strategies' past: in the scene they see
        return est if wrist is seen else fast_replace(est, wrist=seen)

    def after_frame(self) -> None:
        """Work for the next frame that this frame's output does not wait for: every strategy's optional
        ``after_frame(history)`` (history ingest, caches keyed by this frame), then the combiner's. Answers
        are the same whether or not it runs (the strategies' contract, glovedrv.estimation.strategy); the
        daemon runs it after the frame's datagrams were sent, off the latency path."""
        if not self.history:
            return
        if self._after is None:  # the strategies the combiner can call (all, for a combiner that does not say)
            used = getattr(self.combiner, "used_strategies", None)
            names = used(self.strategies) if callable(used) else tuple(self.strategies)
            self._after = {n: self.strategies[n] for n in names if n in self.strategies}
        call_strategies(self._after, "after_frame", tuple(self.history))
        after = getattr(self.combiner, "after_frame", None)
        if callable(after):
            after()

    def warm_up(self) -> None:
        """Make every strategy ready now (those with a ``warm_up()`` method, e.g. the posture prior's model).

        For batch use, where results must not depend on a background load's progress; a strategy whose
        warm-up fails is logged and keeps its own fallback.
        """
        call_strategies(self.strategies, "warm_up")

    def forget_motion(self, reason: str = "", seq: int | None = None) -> None:
        """A cut (glovedrv.temporal.cuts): drop what assumes continuity -- the estimate history, the
        strategies' and the combiner's per-finger memory, the output filter -- and keep what holds for
        the same hand and camera (the combiner's learnt hand scale, the front end's background)."""
        self.cut_count += 1
        log.debug("cut before frame %s (%s): temporal state restarted", seq, reason)
        self.history.clear()
        forget = getattr(self.combiner, "forget_motion", None)
        (forget if callable(forget) else self.combiner.reset)()
        self._reset_strategies()
        self.output.filter.reset()

    def _reset_strategies(self) -> None:
        for s in self.strategies.values():
            s.reset()

    def reset(self) -> None:
        """Forget everything about the stream so far (a new sequence)."""
        self.cuts.reset()
        self.history.clear()
        for part in (self.extractor, self.combiner, self.output):
            try:
                part.reset()
            except Exception as e:  # noqa: BLE001
                log.error("reset of %s failed: %s", type(part).__name__, e)
        self._reset_strategies()
        if self.size is not None:
            self.size.reset()

    def close(self) -> None:
        """Release the front end and stop what the strategies still do in the background (a model build)."""
        call_strategies(self.strategies, "close")
        close = getattr(self.extractor, "close", None)
        if callable(close):
            close()


def marker_wrist(m: MarkerPose) -> WristPose:
    """``m.wrist()`` (geometry.rotation_to_rpy_deg) in plain Python: the per-frame path; tests compare them.

    With m = diag(1, -1, -1) R: pitch = asin m21, yaw = atan2(-m01, m11), roll = atan2(-m20, m22).
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = m.rotation.tolist()
    pitch = math.asin(min(1.0, max(-1.0, -r21)))
    yaw = math.atan2(-r01, -r11)
    roll = math.atan2(r20, -r22)
    p = m.position_mm.tolist()
    return WristPose((float(p[0]), float(p[1]), float(p[2])),
                     (math.degrees(roll), math.degrees(pitch), math.degrees(yaw)))




def online_size(ctx: ComponentContext) -> HandSize | None:
    """The online hand-size estimator the ``online_size`` setting asks for (None, the default: every policy
    but ``thesis``)."""
    on = ctx.settings.online_size
    if on is None:
        on = policy_name(ctx) != "thesis"
    return HandSize(ctx.hand, ctx.camera) if on else None


def build_pipeline(ctx: ComponentContext, registry: Any, *, tables: TableSet | None = None,
                   find: bool = True) -> EstimationPipeline:
    """The pipeline for ``ctx`` from the plugins in ``registry`` (a :class:`glovedrv.plugins.Registry`);
    ``tables``: a loaded table set (default: the one :func:`find_tables` finds for the profile; with
    ``find=False``, none: the caller has looked already).

    Sets OpenCV's thread count for the process (setting ``opencv_threads``, default 1):
    with the default pool (one thread per core) a 640x480 frame took the same time but twice the
    CPU (tools/bench_daemon.py).
    """
    import cv2

    cv2.setNumThreads(int(ctx.settings.opencv_threads))
    name = ctx.settings.extractor
    factory = registry.extractors.get(name)
    if factory is None:
        known = ", ".join(sorted(registry.extractors)) or "none"
        raise PluginError(f"no feature extractor named {name!r} is registered (available: {known})")
    combiner = build_combiner(ctx, registry)
    extractor = factory(ctx)
    strategies = build_strategies(ctx, registry)
    if not strategies:
        raise PluginError("no occlusion strategy is registered: every finger would be held")
    return EstimationPipeline(ctx, extractor, strategies, combiner, tables=tables, find=find)
