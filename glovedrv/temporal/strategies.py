"""Occlusion strategies over time: ``continuation`` (METHOD.md §5) and ``shadow`` (§6).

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
from typing import Any

import numpy as np

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.joints import FINGERS, AnglesDeg
from glovedrv.kinematics import HandGeometry
from glovedrv.profile.models import CameraProfile, ContinuationSettings, HandProfile, ShadowSettings
from glovedrv.temporal.continuation import ContinuationFit, FingerHistory, fit_fingers
from glovedrv.temporal.shadow import IkSolver, ShadowModel, View
from glovedrv.temporal.util import Limits

log = logging.getLogger(__name__)


def _derived_ratios(prof: HandProfile) -> list[float]:
    return [prof.synergies.ip_per_mp] + [prof.synergies.dip_per_pip] * 4


class ContinuationStrategy:
    """§5: continue each hidden finger's recent motion by cubic fits."""

    name = "continuation"
    source = "continuation"  # what answers say in ``source`` (a registered variant keeps it)
    base_confidence = 0.8

    def __init__(self, prof: HandProfile, settings: ContinuationSettings | None = None, *,
                 name: str | None = None) -> None:
        if name is not None:
            self.name = name
        self.prof = prof
        self.cfg = settings or prof.temporal.continuation
        self.observed_only = self.cfg.history == "observed"
        self.limits = Limits(prof)
        self.ratios = _derived_ratios(prof)
        self.reset()

    def reset(self) -> None:
        self.histories = [FingerHistory(self.cfg.history_frames, self.cfg.equal_tol_deg) for _ in FINGERS]
        self.t_visible_s: list[float | None] = [None] * 5
        self._last_t: float | None = None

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
            a = np.asarray(est.angles_deg, dtype=float)
            for r, f in enumerate(FINGERS):
                st = est.fingers.get(f)
                seen = st is not None and st.visible
                if self.observed_only and not seen:
                    continue
                self.histories[r].push(t, a[r])
                if seen:
                    self.t_visible_s[r] = t

    def age_s(self, row: int, t_s: float) -> float:
        tv = self.t_visible_s[row]
        return np.inf if tv is None else max(t_s - tv, 0.0)

    def fits(self, rows: Sequence[int], t_s: float) -> dict[int, ContinuationFit]:
        """§5 fits of the fingers ``rows`` whose history is fresh (batched)."""
        fresh = [r for r in rows if self.age_s(r, t_s) <= self.cfg.max_age_s]
        got = fit_fingers([self.histories[r].arrays() for r in fresh], self.cfg, [self.ratios[r] for r in fresh])
        return {r: f for r, f in zip(fresh, got, strict=True) if f is not None}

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

    def __init__(self, prof: HandProfile, camera: CameraProfile, geom: HandGeometry | None = None,
                 ik: IkSolver | None = None, settings: ContinuationSettings | None = None,
                 shadow_settings: ShadowSettings | None = None, *, name: str | None = None) -> None:
        super().__init__(prof, settings, name=name)
        self.model = ShadowModel(prof, camera, geom, ik, shadow_settings)

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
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
        prev_pose = self.limits.clamp(np.asarray(prev.angles_deg, dtype=float))
        now_pose = prev_pose.copy()
        for r, ans in ctx.answers.items():
            now_pose[r] = ans.angles_deg
        for r, f in fits.items():  # the other hidden fingers: where their own motion carries them
            now_pose[r] = self.limits.clamp_finger(r, f.evaluate(t))
        now = _view_from(now_pose, marker.rotation, marker.position_mm)
        before = _view_from(prev_pose, prev.wrist.rotation_matrix(), prev.wrist.position_mm)
        starts = {r: self.histories[r].arrays()[1][0] for r in fits}
        out: dict[int, FingerAnswer] = {}
        for r, res in self.model.step_many(fits, t, t_prev, now, before, starts).items():
            f = fits[r]
            conf = self.confidence(r, t) * (0.5 if res.action == "left_image" else 1.0)
            out[r] = FingerAnswer(res.angles_deg, self.source, conf,
                                  {"pattern": res.pattern, "action": res.action, "method": f.method})
        return out



def plus_settings(prof: HandProfile) -> tuple[ContinuationSettings, ShadowSettings]:
    """The beyond-the-thesis variant of the profile's settings (``continuation_plus``, ``shadow_plus``):
    history of observed frames only; the palm and the finger's own proximal phalanx as occluders; no
    pattern-4 ray projection (a tip outside every shadow, now and before, is hidden for a reason no
    shadow explains -- marker turned away, a missed detection -- so the previous pose is kept)."""
    t = prof.temporal
    return (t.continuation.model_copy(update={"history": "observed"}),
            t.shadow.model_copy(update={"own_finger": True, "palm": True, "ray_projection": False}))
