"""Hand left the frame (no marker): hold the last pose with decaying confidence, then report no hand.

:class:`OutputStage` is the last per-frame step before the sinks. It takes the estimator's answer
(or None when the frame had no marker) and returns the estimate to send:

- a hand present: the angles are sanitised (NaN / inf -> the last good value), pass through the One
  Euro filter (:mod:`glovedrv.temporal.filters`), are clamped to the profile's limits -- once, after
  the filter, which can leave the abduction narrowing (eq. 2.1) where the pose moves fast -- and kept
  as "last good";
- no marker: for ``no_hand_after_s`` the last good pose is held with every finger's confidence
  multiplied by ``0.5 ** (age / half_life_s)`` and source ``hold``; after that the estimate has
  ``hand_present=False``, confidence 0 and source ``none`` (angles: still the last pose, so a consumer
  that ignores the flag sees no jump). Before any hand was seen the pose is the profile's rest pose
  (every joint at its lower limit, abduction 0, clamped).

Whatever comes in, what goes out is finite and within the limits (tests/test_temporal_hold.py checks
this with hypothesis over random sequences).
"""

from __future__ import annotations

import logging
import math

import numpy as np
import numpy.typing as npt

from glovedrv.joints import FINGERS, MP_ABD, AnglesDeg
from glovedrv.limits import JointLimits
from glovedrv.profile.models import HandProfile
from glovedrv.temporal.filters import OneEuroFilter
from glovedrv.temporal.util import fast_replace
from glovedrv.types import Estimate, FingerState

log = logging.getLogger(__name__)

Arr = npt.NDArray[np.float64]


def rest_pose(prof: HandProfile) -> AnglesDeg:
    """Open hand at the lower limits, abduction 0 (clamped), (5, 4) degrees."""
    lim = JointLimits.from_profile(prof)
    a = lim.lo.copy()
    a[1:, MP_ABD] = 0.0
    return lim.clamp(a)


def _clean(state: FingerState | None) -> FingerState:
    if state is None:
        return FingerState(False, "none", 0.0)
    c = float(state.confidence)
    if 0.0 <= c <= 1.0:  # the usual case: pass it on as it is
        return state
    return FingerState(bool(state.visible), str(state.source), min(max(c, 0.0), 1.0) if math.isfinite(c) else 0.0)


class OutputStage:
    """Hold / no-hand logic and output filtering; one per stream (``reset()`` between sequences)."""

    def __init__(self, prof: HandProfile, *, filtering: bool | None = None) -> None:
        self.prof = prof
        self.limits = JointLimits.from_profile(prof)
        cfg = prof.temporal
        self.hold_cfg = cfg.hold
        self.filtering = cfg.filter.enabled if filtering is None else bool(filtering)
        self.filter = OneEuroFilter(cfg.filter)
        self.reset()

    def reset(self) -> None:
        self.filter.reset()
        self._last: AnglesDeg = rest_pose(self.prof)
        self._last_conf: dict[str, float] = dict.fromkeys(FINGERS, 0.0)
        self._t_seen_s: float | None = None
        self._present = False

    def finite(self, angles_deg: npt.ArrayLike) -> AnglesDeg:
        """(5, 4) angles with NaN / inf replaced by the last good value (a wrong shape: the last good pose)."""
        a = np.asarray(angles_deg, dtype=float)
        if a.shape != (5, 4):
            log.warning("estimate angles have shape %s, expected (5, 4); holding the last pose", a.shape)
            return self._last.copy()
        if not np.isfinite(a).all():
            a = np.where(np.isfinite(a), a, self._last)
        return a

    def sanitise(self, angles_deg: npt.ArrayLike) -> AnglesDeg:
        """:meth:`finite`, clamped to the profile's limits (a new array)."""
        return self.limits.clamp(self.finite(angles_deg))

    def process(self, estimate: Estimate | None, *, seq: int, timestamp_ns: int) -> Estimate:
        """The estimate to emit for frame ``seq``: ``estimate`` is None when no hand (marker) was seen."""
        t = timestamp_ns / 1e9
        if estimate is not None and estimate.hand_present:
            if not self._present:
                self.filter.reset()  # the hand came back: do not glide from the stale pose
            if self.filtering:  # the output stage's one clamp: after the filter
                a = self.limits.clamp(self.filter.filter(t, self.finite(estimate.angles_deg)))
            else:
                a = self.sanitise(estimate.angles_deg)
            self._last, self._t_seen_s, self._present = a, t, True
            fingers = {f: _clean(estimate.fingers.get(f)) for f in FINGERS}
            self._last_conf = {f: s.confidence for f, s in fingers.items()}
            return fast_replace(estimate, angles_deg=a.copy(), fingers=fingers)
        self._present = False
        age = np.inf if self._t_seen_s is None else max(t - self._t_seen_s, 0.0)
        hand = self.prof.hand
        if age <= self.hold_cfg.no_hand_after_s:
            decay = 0.5 ** (age / self.hold_cfg.half_life_s)
            fingers = {f: FingerState(False, "hold", self._last_conf[f] * decay) for f in FINGERS}
            return Estimate(seq, timestamp_ns, hand, self._last.copy(), None, fingers, hand_present=True)
        fingers = {f: FingerState(False, "none", 0.0) for f in FINGERS}
        return Estimate(seq, timestamp_ns, hand, self._last.copy(), None, fingers, hand_present=False)
