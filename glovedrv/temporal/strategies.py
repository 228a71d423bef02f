"""Occlusion strategies over time: ``continuation`` (docs/method.md §5) and ``shadow`` (§6).

Both follow :class:`glovedrv.estimation.strategy.OcclusionStrategy`. They keep per-finger joint
histories built from the estimator's past outputs (``ctx.history``, newest last): each new past
estimate is added once (by time), and a frame equal to the finger's previous one is not added
(§5). Times are the estimates' capture timestamps, in seconds. ``history: all`` (the thesis) adds
every output frame, continued ones included; ``history: observed`` only frames in which the tip was
seen, so a long occlusion cannot feed the fit its own extrapolations (the cubics then stop
``max_extrapolation_s`` after the last sighting).

- ``continuation``: the §5 fit evaluated at the current frame's time; no answer when the finger has
  fewer than ``min_frames`` history frames or was last visible more than ``max_age_s`` ago.
- ``shadow``: the same continuation estimate, checked against the shadow space of the other fingers
  in the current and the previous frame (Table 2.5, :class:`glovedrv.temporal.shadow.ShadowModel`).
  ``extra["pattern"]`` and ``extra["action"]`` say which row of the table decided.

Confidence: ``base * 0.5 ** (age / half_life)``, age = time since the tip was last seen; half-life =
``max_age_s / 2``; base 0.8 for continuation, 0.85 for shadow (it checks the estimate against the
geometry).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.joints import FINGERS, AnglesDeg
from glovedrv.kinematics import HandGeometry
from glovedrv.limits import JointLimits
from glovedrv.profile.models import CameraProfile, ContinuationSettings, HandProfile, ShadowSettings
from glovedrv.temporal.continuation import ContinuationFit, FingerHistory, fit_fingers
from glovedrv.temporal.shadow import IkSolver, ShadowModel, View

log = logging.getLogger(__name__)


def _derived_ratios(prof: HandProfile) -> list[float]:
    return [prof.synergies.ip_per_mp] + [prof.synergies.dip_per_pip] * 4


class ContinuationStrategy:
    """§5: continue each hidden finger's recent motion by cubic fits."""

    name = "continuation"
    source = "continuation"  # what answers say in ``source`` (a registered variant keeps it)
    base_confidence = 0.8
    # after_frame fits every finger ahead of the next frame (off the latency path, ~0.2 ms a frame): on for
    # the shadow strategies, which the combiner asks first; continuation alone is their fallback
    prefit = False

    def __init__(self, prof: HandProfile, settings: ContinuationSettings | None = None, *,
                 name: str | None = None) -> None:
        if name is not None:
            self.name = name
        self.prof = prof
        self.cfg = settings or prof.temporal.continuation
        self.observed_only = self.cfg.history == "observed"
        self.limits = JointLimits.from_profile(prof)
        self.ratios = _derived_ratios(prof)
        self.reset()

    def reset(self) -> None:
        self.histories = [FingerHistory(self.cfg.history_frames, self.cfg.equal_tol_deg) for _ in FINGERS]
        self.t_visible_s: list[float | None] = [None] * 5
        self._last_t: float | None = None
        # per finger: (history t array, angles array, its fit) -- reused while the history is unchanged
        self._fit_memo: list[tuple[Any, Any, ContinuationFit | None] | None] = [None] * 5
        self._asked_seq: int | None = None  # the frame a shadow strategy was last asked about (after_frame)

    def after_frame(self, history: Sequence[Any]) -> None:
        """Optional per-frame hook, called after the frame's output was sent (off the latency path) with the
        estimator's history right after this frame's estimate was appended (newest last).

        Ingests that estimate and, with ``prefit`` (the shadow strategies), fits every finger's history as
        it now stands (one batched fit, ~0.2 ms), so the next :meth:`estimate` -- a tip that hides next
        frame included -- finds its fits ready. Answers are the same whether or not it is called (code
        driving ``EstimationPipeline.estimate_features`` itself may never call it): whatever it prepares is
        used only while still valid (a fit only for the very history arrays it was made from)."""
        self.ingest(history)
        if not history or not self._prepare_for(history[-1]):
            return
        est = history[-1]
        if est.hand_present and est.wrist is not None:
            self.fits(range(5), est.timestamp_ns / 1e9)

    def _prepare_for(self, est: Any) -> bool:
        """Whether :meth:`after_frame` prepares more than the ingest: ``prefit`` strategies only, and only after a
        frame they were asked about (a hidden finger whose tip was seen recently: likely asked again next frame).
        Preparing after every frame cost the daemon ~0.5 ms of CPU per frame for the ~1 frame in 10 that uses it;
        a frame where a tip first hides does its own fits, as in batch use."""
        return self.prefit and self._asked_seq == est.seq

    # ------------------------------------------------------------ history

    def ingest(self, history: Sequence[Any]) -> None:
        """Add the past estimates (``Estimate`` objects, newest last) newer than the last one added."""
        if not history:
            return
        if self._last_t is not None and history[-1].timestamp_ns / 1e9 < self._last_t:
            self.reset()  # time went back: a new sequence
        new = []
        for est in reversed(history):
            if self._last_t is not None and est.timestamp_ns / 1e9 <= self._last_t:
                break
            new.append(est)
        for est in reversed(new):
            t = est.timestamp_ns / 1e9
            self._last_t = t
            if not est.hand_present or est.wrist is None:
                continue
            a = np.asarray(est.angles_deg, dtype=float).tolist()  # plain floats: up to ~30 estimates at once
            for r, f in enumerate(FINGERS):
                st = est.fingers.get(f)
                seen = st is not None and st.visible
                if self.observed_only and not seen:
                    continue
                self.histories[r].push_values(t, a[r])
                if seen:
                    self.t_visible_s[r] = t

    def age_s(self, row: int, t_s: float) -> float:
        tv = self.t_visible_s[row]
        return np.inf if tv is None else max(t_s - tv, 0.0)

    def fits(self, rows: Sequence[int], t_s: float) -> dict[int, ContinuationFit]:
        """§5 fits of the fingers ``rows`` whose history is fresh (batched)."""
        fresh = [r for r in rows if self.age_s(r, t_s) <= self.cfg.max_age_s]
        memo = self._fit_memo
        todo, arrays = [], []
        for r in fresh:  # a finger's fit is reused while its history arrays are the same objects
            h = self.histories[r].arrays()
            m = memo[r]
            if m is None or m[0] is not h[0] or m[1] is not h[1]:
                todo.append(r)
                arrays.append(h)
        if todo:
            got = fit_fingers(arrays, self.cfg, [self.ratios[r] for r in todo])
            for r, h, f in zip(todo, arrays, got, strict=True):
                memo[r] = (h[0], h[1], f)
        return {r: f for r in fresh if (f := memo[r][2]) is not None}  # type: ignore[index]

    def confidence(self, row: int, t_s: float) -> float:
        return float(self.base_confidence * 0.5 ** (self.age_s(row, t_s) / (0.5 * self.cfg.max_age_s)))

    # ------------------------------------------------------------ strategy

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        self.ingest(ctx.history)
        t = ctx.features.timestamp_ns / 1e9
        out: dict[int, FingerAnswer] = {}
        for r, fit in self.fits(fingers, t).items():
            a = self.limits.clamp_finger(r, fit.evaluate(t))
            out[r] = FingerAnswer(a, self.source, self.confidence(r, t), {"method": fit.method, "reason": fit.reason})
        return out


def _view_from(pose: AnglesDeg, rotation: np.ndarray, position_mm: Any) -> View:
    return View(np.asarray(pose, dtype=float), np.asarray(rotation, dtype=float),
                np.asarray(position_mm, dtype=float))


class ShadowStrategy(ContinuationStrategy):
    """§6: continuation checked against the shadow space of the other fingers (Table 2.5)."""

    name = "shadow"
    source = "shadow"
    base_confidence = 0.85
    prefit = True

    def __init__(self, prof: HandProfile, camera: CameraProfile, geom: HandGeometry | None = None,
                 ik: IkSolver | None = None, settings: ContinuationSettings | None = None,
                 shadow_settings: ShadowSettings | None = None, *, name: str | None = None) -> None:
        super().__init__(prof, settings, name=name)
        self.model = ShadowModel(prof, camera, geom, ik, shadow_settings)

    def reset(self) -> None:
        super().reset()
        self._before: _Before | None = None

    def after_frame(self, history: Sequence[Any]) -> None:
        """:meth:`ContinuationStrategy.after_frame`, and the next frame's ``before`` view: this frame's
        estimate as the previous frame -- its joints and which of its five tips are in shadow. Kept with the
        estimate's ``timestamp_ns`` / ``seq`` (and checked against its angles and wrist), so a stale one is
        never used."""
        super().after_frame(history)
        self._before = None
        est = history[-1] if history else None
        if est is None or est.wrist is None or not est.hand_present or not self._prepare_for(est):
            return
        view = self._before_view(est)
        self._before = _Before(est.timestamp_ns, est.seq, est, view, self.model.tips_inside(range(5), view))

    def _before_view(self, prev: Any) -> View:
        return _view_from(self.limits.clamp(np.asarray(prev.angles_deg, dtype=float)), prev.wrist.rotation_matrix(),
                          prev.wrist.position_mm)

    def _cached_before(self, prev: Any) -> _Before | None:
        c = self._before
        if c is None or c.timestamp_ns != prev.timestamp_ns or c.seq != prev.seq:
            return None
        if c.estimate is prev:
            return c
        same = (np.array_equal(np.asarray(c.estimate.angles_deg), np.asarray(prev.angles_deg))
                and np.array_equal(np.asarray(c.estimate.wrist.position_mm), np.asarray(prev.wrist.position_mm))
                and np.array_equal(np.asarray(c.estimate.wrist.rotation_deg), np.asarray(prev.wrist.rotation_deg)))
        return c if same else None

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        self._asked_seq = ctx.features.seq
        self.ingest(ctx.history)
        marker = ctx.features.marker
        prev = ctx.history[-1] if ctx.history else None
        if marker is None or prev is None or prev.wrist is None or not prev.hand_present:
            return {}
        t = ctx.features.timestamp_ns / 1e9
        t_prev = prev.timestamp_ns / 1e9
        if not t > t_prev:
            return {}
        fits = self.fits(fingers, t)
        if not fits:
            return {}
        cached = self._cached_before(prev)
        before = cached.view if cached is not None else self._before_view(prev)
        now_pose = before.pose_deg.copy()  # the previous output, clamped
        for r, ans in ctx.answers.items():
            now_pose[r] = ans.angles_deg
        for r, f in fits.items():  # the other hidden fingers: where their own motion carries them
            now_pose[r] = self.limits.clamp_finger(r, f.evaluate(t))
        now = _view_from(now_pose, marker.rotation, marker.position_mm)
        starts = {r: self.histories[r].arrays()[1][0] for r in fits}
        out: dict[int, FingerAnswer] = {}
        steps = self.model.step_many(fits, t, t_prev, now, before, starts,
                                     prev_inside=cached.inside if cached is not None else None)
        for r, res in steps.items():
            f = fits[r]
            conf = self.confidence(r, t) * (0.5 if res.action == "left_image" else 1.0)
            out[r] = FingerAnswer(res.angles_deg, self.source, conf,
                                  {"pattern": res.pattern, "action": res.action, "method": f.method})
        return out


@dataclass(frozen=True)
class _Before:
    """A previous frame's view prepared by :meth:`ShadowStrategy.after_frame` (with the estimate it is of)."""

    timestamp_ns: int
    seq: int
    estimate: Any
    view: View
    inside: np.ndarray  # (5,) bool: tips_inside(range(5), view)


def plus_settings(prof: HandProfile) -> tuple[ContinuationSettings, ShadowSettings]:
    """The beyond-the-thesis variant of the profile's settings (``continuation_plus``, ``shadow_plus``):
    history of observed frames only; the palm and the finger's own proximal phalanx as occluders; no
    pattern-4 ray projection (a tip outside every shadow, now and before, is hidden for a reason no
    shadow explains -- marker turned away, a missed detection -- so the previous pose is kept)."""
    t = prof.temporal
    return (t.continuation.model_copy(update={"history": "observed"}),
            t.shadow.model_copy(update={"own_finger": True, "palm": True, "ray_projection": False}))


def _continuation_plus(ctx: Any) -> ContinuationStrategy:
    return ContinuationStrategy(ctx.hand, plus_settings(ctx.hand)[0], name="continuation_plus")


def _shadow_plus(ctx: Any) -> ShadowStrategy:
    co, sh = plus_settings(ctx.hand)
    return ShadowStrategy(ctx.hand, ctx.camera, settings=co, shadow_settings=sh, name="shadow_plus")


FACTORIES: dict[str, Any] = {
    "continuation": lambda ctx: ContinuationStrategy(ctx.hand),
    "shadow": lambda ctx: ShadowStrategy(ctx.hand, ctx.camera),
    "continuation_plus": _continuation_plus,
    "shadow_plus": _shadow_plus,
}


@hookimpl
def glovedrv_register_occlusion_strategies(register: Register) -> None:
    """Built-in plugin: ``continuation`` and ``shadow`` with the profile's ``temporal`` settings, and their
    ``_plus`` variants with :func:`plus_settings` (their answers still say ``continuation`` / ``shadow``)."""
    for name, factory in FACTORIES.items():
        register(name, factory)
