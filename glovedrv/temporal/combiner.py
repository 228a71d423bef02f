"""The temporal combiner: per finger and per frame, which strategy's answer to use.

Implements :class:`glovedrv.estimation.strategy.Combiner`. Each frame, fingers are put in groups and
each group's strategies run in order on the fingers still unanswered (a strategy answers only those
it can; later strategies see the earlier answers in ``ctx.answers``):

1. **visible** tips (``features.tip_visible``): ``ik``.
1b. **out of view**: a hidden tip whose finger reaches past the image border (``out_of_view``,
   :mod:`glovedrv.temporal.out_of_view`) is answered there (its reference, moved with the other fingers);
   the groups below take the rest, reading the silhouette grown by what lies beyond the border.
2. **recently hidden** tips -- hidden for at most ``max_age_s`` (profile ``temporal.continuation``)
   and the hand silhouette's area and hull perimeter within ``silhouette_change`` (relative) of what
   they were the last frame the tip was seen: ``shadow`` (§6, which includes the §5 continuation),
   then ``continuation`` alone (policy ``best``: their ``_plus`` variants). Right after a tip
   vanishes the motion is the best evidence.
3. **held** (policy ``held``, ``best``: ``hold``): hidden longer than ``max_age_s``, but the silhouette
   is still within ``silhouette_change`` of the last frame the tip was seen and the recent / held
   group answered the finger in every frame since -- nothing says the finger moved, so its previous
   answer is kept rather than switching to the tables.
4. **stale** hidden tips (hidden longer, or the silhouette changed: the hand did something the
   history cannot know): the per-frame tables, ``aspect_table`` (thumb) then ``table``; a posture
   prior (``posture``, :mod:`glovedrv.temporal.posture`) first when the policy lists it, and for the
   thumb the aspect reading under a grasp prior (``aspect_prior``, :mod:`glovedrv.temporal.thumb_prior`).
5. whatever is still unanswered: ``hold`` (the estimator's).

Policy ``size_adapt`` (``best``): before the stale group, the frame's silhouette features are divided
by the hand's observed scale against the profile's model (:mod:`glovedrv.temporal.size_adapt`, learnt
on frames where every tip was seen), so the tables and the posture prior read a hand of the
profile's size; the thesis policy leaves the features as measured.

The stale group's strategies see, in ``ctx.never_seen``, the hidden fingers whose tips have not been seen
since the start or the last cut (``forget_motion``): no temporal evidence about them at all, as in every
unrelated still. The posture prior reads it (its saturation rule, docs/temporal.md); it is empty when every
hidden finger has been seen.

Each answer keeps the ``source`` and ``confidence`` its strategy gave; the combiner adds
its group as ``why`` (``visible`` / ``recent`` / ``held`` / ``stale`` / ``silhouette`` / ``fallback``). A strategy the
registry does not have is skipped, so a policy may name optional ones.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer, OcclusionStrategy, Why
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.temporal.out_of_view import SOURCE as OUT_OF_VIEW
from glovedrv.temporal.out_of_view import completed_features
from glovedrv.temporal.size_adapt import SilhouetteScale
from glovedrv.temporal.util import fast_replace

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CombinerPolicy:
    """Strategy names per group, in the order tried (docs/temporal.md)."""

    visible: tuple[str, ...] = ("ik",)
    recent: tuple[str, ...] = ("shadow", "continuation")
    stale: tuple[str, ...] = ("aspect_table", "table")
    fallback: tuple[str, ...] = ("hold",)
    recent_rows: tuple[int, ...] = (0, 1, 2, 3, 4)  # fingers the recent group may take (others: tables)
    silhouette_change: float = 0.06  # relative change of area or hull perimeter that makes history stale
    max_age_s: float | None = None  # None: the profile's temporal.continuation.max_age_s
    size_adapt: bool = False  # divide the silhouette features by the hand's observed scale (size_adapt.py)
    # a finger past max_age whose silhouette is still as when its tip was last seen, and that the recent group
    # (or this one) answered ever since, keeps its previous answer (group "held") instead of the tables
    held: tuple[str, ...] = ()
    # tried first for every hidden finger: one whose tip is outside the image is answered there (out_of_view.py)
    out_of_view: tuple[str, ...] = ("out_of_view",)
    # run last, every frame, with every answer in ctx.answers and the stale group's hidden long fingers as
    # ``fingers``: may replace those answers (the outline refiner, outline.py); also sees the visible ones
    refine: tuple[str, ...] = ()

    def names(self) -> frozenset[str]:
        return frozenset((*self.visible, *self.recent, *self.stale, *self.fallback, *self.held, *self.out_of_view,
                          *self.refine))


THESIS_POLICY = CombinerPolicy()
BEST_POLICY = CombinerPolicy(recent=("shadow_plus", "continuation_plus"),
                             stale=("aspect_prior", "aspect_table", "posture", "table"), size_adapt=True,
                             held=("hold",), refine=("outline",))
# per frame only (no temporal strategies, out_of_view included): IK for visible tips, the tables for hidden
# ones, else hold
TABLES_POLICY = CombinerPolicy(recent=(), out_of_view=())


class TemporalCombiner:
    """Stateful (last-visible times and silhouettes per finger); ``reset()`` on a new sequence."""

    def __init__(self, policy: CombinerPolicy = THESIS_POLICY) -> None:
        self.policy = policy
        self.scale: SilhouetteScale | None = None  # built on first use (needs the frame's profiles)
        self._scale_failed = False
        # a frame whose five fingers were all answered before the silhouette strategies: its size sample
        # (a render) waits for after_frame -- nothing in that frame reads the corrected features
        self._pending_observe: tuple[EstimationContext, dict[int, FingerAnswer]] | None = None
        self.reset()

    def reset(self) -> None:
        self._pending_observe = None  # it belonged to the sequence being forgotten
        if self.scale is not None:
            self.scale.reset()
        self.forget_motion()

    def after_frame(self) -> None:
        """Between frames: the size sample a frame left pending (the estimator calls this after its
        strategies' ``after_frame``; the next :meth:`combine` does it otherwise -- same state either way)."""
        pending, self._pending_observe = self._pending_observe, None
        if pending is not None and self.scale is not None and not self._scale_failed:
            try:
                self.scale.observe(*pending)
            except Exception as e:  # noqa: BLE001 - an optional refinement must never cost the frame
                self._scale_failure(e)

    def _scale_failure(self, e: Exception) -> None:
        """Size adaptation raised: off for good, said once."""
        self._scale_failed = True
        log.error("size adaptation failed (%s: %s); features are used as measured from now on",
                  type(e).__name__, e)

    def forget_motion(self) -> None:
        """A cut (glovedrv.temporal.cuts): forget when and how each tip was last seen, keep the hand's
        learnt silhouette scale (same hand, same camera)."""
        self.after_frame()  # the last frame's sample still counts
        self._t_seen: list[float | None] = [None] * 5
        self._sil_seen: list[tuple[float, float] | None] = [None] * 5
        self._t_last: float | None = None
        self._out_seen = [False] * 5  # answered out_of_view since the start / last cut (its state was observed)
        self._chain = [False] * 5  # answered by the recent / held group every frame since its tip was last seen
        self.last_groups: dict[int, Why] = {}
        self.last_never_seen: frozenset[int] = frozenset()  # hidden rows not seen since the start / last cut

    def _silhouette(self, ctx: EstimationContext) -> tuple[float, float] | None:
        s = ctx.features.silhouette
        if s is None or not (s.area_mm2 > 0 and s.perimeter_mm > 0):
            return None
        return float(s.area_mm2), float(s.perimeter_mm)

    def groups(self, ctx: EstimationContext) -> dict[int, Why]:
        """Classify the five fingers for this frame (and update the per-finger memory)."""
        t = ctx.features.timestamp_ns / 1e9
        if self._t_last is not None and t < self._t_last:
            self.reset()
        self._t_last = t
        max_age = self.policy.max_age_s if self.policy.max_age_s is not None else \
            ctx.hand.temporal.continuation.max_age_s
        sil = self._silhouette(ctx)
        vis = np.asarray(ctx.features.tip_visible, dtype=bool)
        out: dict[int, Why] = {}
        for r in range(5):
            if vis[r]:
                self._t_seen[r], self._sil_seen[r] = t, sil
                self._chain[r] = True
                out[r] = "visible"
                continue
            seen, s0 = self._t_seen[r], self._sil_seen[r]
            changed = s0 is not None and sil is not None and max(
                abs(sil[0] / s0[0] - 1.0), abs(sil[1] / s0[1] - 1.0)) > self.policy.silhouette_change
            if seen is None or t - seen > max_age or r not in self.policy.recent_rows:
                held = bool(self.policy.held) and seen is not None and r in self.policy.recent_rows and not changed \
                    and sil is not None and self._chain[r]
                out[r] = "held" if held else "stale"
            elif changed:
                out[r] = "silhouette"
            else:
                out[r] = "recent"
        self.last_groups = out
        self.last_never_seen = frozenset(r for r in range(5) if not vis[r] and self._t_seen[r] is None
                                         and not self._out_seen[r])
        return out

    def extra_strategies(self, strategies: Mapping[str, OcclusionStrategy]) -> tuple[str, ...]:
        """Third-party strategies the policy does not name (marked ``third_party`` by
        :func:`glovedrv.pipeline.build_strategies`): tried first for hidden fingers, so installing one
        takes effect; each answers only the fingers it can."""
        names = self.policy.names()
        return tuple(n for n, s in strategies.items() if getattr(s, "third_party", False) and n not in names)

    def used_strategies(self, strategies: Mapping[str, OcclusionStrategy]) -> tuple[str, ...]:
        """The registered strategies :meth:`combine` can call: the policy's and any third-party ones (the
        estimator gives only these ``after_frame``; a registered built-in the policy never calls gets none)."""
        names, extra = self.policy.names(), self.extra_strategies(strategies)
        return tuple(n for n in strategies if n in names or n in extra)

    def combine(self, ctx: EstimationContext,
                strategies: Mapping[str, OcclusionStrategy]) -> dict[int, FingerAnswer]:
        if self._pending_observe is not None:
            self.after_frame()  # not called since the last frame (batch use): the same order of samples
        groups = self.groups(ctx)
        answers: dict[int, FingerAnswer] = {}
        extra = self.extra_strategies(strategies)
        stages: list[tuple[Sequence[str], list[int], str | None]] = [
            (self.policy.visible, [r for r, g in groups.items() if g == "visible"], None),
            (self.policy.out_of_view, [r for r, g in groups.items() if g != "visible"], None),
            ((*extra, *self.policy.recent), [r for r, g in groups.items() if g == "recent"], None),
            (self.policy.held, [r for r, g in groups.items() if g == "held"], None),
            ((*extra, *self.policy.stale), [r for r, g in groups.items() if g in ("stale", "silhouette")], None),
        ]
        temporal: set[int] = set()  # hidden fingers the recent / held group answered
        for i, (names, rows, _) in enumerate(stages):
            if i == 4:  # the per-frame silhouette strategies read the whole hand's features, size-corrected
                feats = completed_features(ctx.features, answers) if self.policy.out_of_view else ctx.features
                ctx = ctx if feats is ctx.features else fast_replace(ctx, features=feats)
                ctx = self._size_corrected(ctx, answers)
                if self.last_never_seen:  # ... and learn which hidden fingers have no history at all
                    ctx = fast_replace(ctx, never_seen=self.last_never_seen)
                temporal = {r for r in answers if groups[r] in ("recent", "held")
                            or answers[r].source == OUT_OF_VIEW}
            self._run(ctx, strategies, names, rows, answers, groups)
        # visible fingers IK could not solve, and recent ones no temporal strategy answered, go to the tables
        left = [r for r in range(5) if r not in answers and groups[r] != "stale" and groups[r] != "silhouette"]
        self._run(ctx, strategies, self.policy.stale, left, answers, groups)
        left = [r for r in range(5) if r not in answers]
        self._run(ctx, strategies, self.policy.fallback, left, answers, dict.fromkeys(left, "fallback"))
        self._refine(ctx, strategies, answers)
        for r, ans in answers.items():
            if ans.source == OUT_OF_VIEW:
                self._out_seen[r] = True
        for r, g in groups.items():  # the chain of temporal answers breaks once anything else answers a hidden finger
            if g != "visible" and r not in temporal:
                self._chain[r] = False
        return answers

    def _refine(self, ctx: EstimationContext, strategies: Mapping[str, OcclusionStrategy],
                answers: dict[int, FingerAnswer]) -> None:
        rows = [r for r in range(1, 5) if r in answers and answers[r].why in ("stale", "silhouette")
                and answers[r].source != OUT_OF_VIEW]
        for name in self.policy.refine:
            strat = strategies.get(name)
            if strat is None:
                continue
            got = strat.estimate(fast_replace(ctx, answers=dict(answers)), rows)
            for r, ans in got.items():
                if r in rows:
                    answers[r] = ans

    def _size_corrected(self, ctx: EstimationContext, answers: dict[int, FingerAnswer]) -> EstimationContext:
        """Policy ``size_adapt``: learn the hand's silhouette scale from all-visible frames, correct by it."""
        if not self.policy.size_adapt:
            return ctx
        if self._scale_failed:
            return ctx
        try:
            if self.scale is None:
                self.scale = SilhouetteScale(ctx.hand, ctx.camera)
            if len(answers) == 5:  # every finger answered: no strategy reads the corrected features this frame
                self._pending_observe = (ctx, dict(answers))
                return ctx
            self.scale.observe(ctx, answers)
            feats = self.scale.correct(ctx.features)
            return ctx if feats is ctx.features else fast_replace(ctx, features=feats)
        except Exception as e:  # noqa: BLE001 - an optional refinement must never cost the frame
            self._scale_failure(e)
            return ctx

    def _run(self, ctx: EstimationContext, strategies: Mapping[str, OcclusionStrategy], names: Sequence[str],
             rows: list[int], answers: dict[int, FingerAnswer], why: Mapping[int, Why]) -> None:
        for name in names:
            todo = [r for r in rows if r not in answers]
            if not todo:
                return
            strat = strategies.get(name)
            if strat is None:
                continue
            got = strat.estimate(fast_replace(ctx, answers=dict(answers)), todo)
            for r, ans in got.items():
                if r in todo:
                    answers[r] = fast_replace(ans, why=why.get(r, ""))


@hookimpl
def glovedrv_register_policies(register: Register) -> None:
    """Built-in plugin: the policies ``best`` (the default), ``thesis`` and ``tables`` (docs/temporal.md)."""
    register("best", BEST_POLICY)
    register("thesis", THESIS_POLICY)
    register("tables", TABLES_POLICY)
