"""The coupling step of ``glovedrv setup``'s calibration: each long finger's own MP vs PIP coupling from
the calibration capture's fist (docs/setup.md, "Per-finger coupling").

In the fist the tips are hidden, but the marker gives the hand's pose in millimetres, so the outline
can be read in the hand frame: how far each finger's strip reaches past its knuckle
(``Features.finger_reach_mm``). A curled finger reaches about its PIP knuckle, ``L1 cos(MP)`` plus the
finger's radius, so the reach says the fist's MP flexion and hardly anything else (the middle and
distal phalanges fold back under the proximal one):

1. **offset** -- per finger, the median over the open-hand holds of measured minus predicted reach of
   the flat finger (:class:`glovedrv.temporal.outline.OutlineModel`): what segmentation and the
   model's capsules leave off (a few mm), taken off the fist's readings;
2. **fist MP** -- per fist frame and finger, the MP (over the finger's ``mp_flex`` range, step
   :data:`MP_STEP_DEG`) whose predicted reach at PIP :data:`PIP_FIST_DEG` comes closest to the
   corrected reading; the median over the fist hold's frames;
3. **coupling** -- ``mp_from_pip = fist MP / PIP_FIST_DEG``: the grasp synergy's MP = k PIP, clamped
   to the MP range, then passes through the fist that was seen.

DIP vs PIP is not fitted: its effect on the reach is within a millimetre once the tip is hidden, and
while the tip is seen the tip's camera ray leaves the split free (docs/setup.md). A finger's
``dip_from_pip`` keeps what the starting profile had (null: the shared ``synergies.dip_per_pip``).
A finger with fewer than :data:`MIN_FRAMES` readings, a fist MP below :data:`MIN_FIST_MP_DEG` (no fist
was made) or readings scattered more than :data:`MAX_SPREAD_DEG` keeps its coupling, with a warning.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from glovedrv.joints import DIP, MP_FLEX, PIP
from glovedrv.limits import limit_arrays
from glovedrv.profile.models import MP_FROM_PIP_RANGE, CameraProfile, HandProfile
from glovedrv.synergy import dip_ratios
from glovedrv.types import Features, Frame

log = logging.getLogger(__name__)

LONG = ("index", "middle", "ring", "little")
ROWS = (1, 2, 3, 4)
PIP_FIST_DEG = 100.0  # the fist the calibration asks for: a tight fist (real hands' fists: PIP 95-110)
MP_STEP_DEG = 0.5
MIN_FRAMES = 5
MIN_FIST_MP_DEG = 20.0
MAX_SPREAD_DEG = 15.0  # interquartile range of the per-frame fist MP readings


@dataclass(frozen=True)
class CouplingFit:
    """What the capture says about each long finger's MP vs PIP coupling (index..little; NaN: no fit)."""

    fist_mp_deg: tuple[float, float, float, float]  # median fist MP flexion, degrees
    spread_deg: tuple[float, float, float, float]  # interquartile range of the per-frame readings, degrees
    offset_mm: tuple[float, float, float, float]  # open-hand reach offset taken off the fist readings
    frames: tuple[int, int, int, int]  # fist frames with a reading
    at_limit: tuple[bool, bool, bool, bool]  # the fist MP is at the top of the finger's range (k at least that)

    @property
    def mp_from_pip(self) -> tuple[float, ...]:
        return tuple(m / PIP_FIST_DEG for m in self.fist_mp_deg)


def _candidates(hand: HandProfile) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(4, n, 4) fist candidates per long finger (MP over its range, PIP at the fist, DIP by the profile's
    ratio, no abduction) and (4, n) their MP."""
    lo_all, hi_all = limit_arrays(hand)
    lo, hi = np.asarray(lo_all, dtype=float)[1:], np.asarray(hi_all, dtype=float)[1:]
    n = int(round(float(np.max(hi[:, MP_FLEX] - lo[:, MP_FLEX])) / MP_STEP_DEG)) + 1
    mp = np.stack([np.linspace(lo[j, MP_FLEX], hi[j, MP_FLEX], n) for j in range(4)])
    pip = np.clip(PIP_FIST_DEG, lo[:, PIP], hi[:, PIP])
    cand = np.zeros((4, n, 4))
    cand[..., MP_FLEX] = mp
    cand[..., PIP] = pip[:, None]
    cand[..., DIP] = np.clip(dip_ratios(hand) * pip, lo[:, DIP], hi[:, DIP])[:, None]
    return cand, mp


def _reach(f: Features) -> npt.NDArray[np.float64] | None:
    if f.marker is None or f.finger_reach_mm is None:
        return None
    return np.asarray(f.finger_reach_mm, dtype=float)[1:]


def fit_coupling(open_features: Sequence[Features], fist_features: Sequence[Features],
                 hand: HandProfile) -> CouplingFit:
    """Each long finger's fist MP from the outline's reach (module docstring), for the geometry of ``hand``."""
    from glovedrv.temporal.outline import OutlineModel

    model = OutlineModel(hand)
    flat = np.zeros((4, 1, 4))
    offsets = []
    for f in open_features:
        r = _reach(f)
        if r is not None:
            offsets.append(r - model.own_reach(ROWS, flat, f.marker.rotation, f.marker.position_mm)[:, 0])  # type: ignore[union-attr]
    off = np.zeros(4)
    if offsets:
        o = np.asarray(offsets)
        off = np.array([float(np.median(c[np.isfinite(c)])) if np.isfinite(c).sum() >= MIN_FRAMES else 0.0
                        for c in o.T])
    cand, mp = _candidates(hand)
    readings: list[npt.NDArray[np.float64]] = []
    for f in fist_features:
        r = _reach(f)
        if r is None:
            continue
        pred = model.own_reach(ROWS, cand, f.marker.rotation, f.marker.position_mm)  # type: ignore[union-attr]
        err = np.abs(pred - (r - off)[:, None])
        best = mp[np.arange(4), np.argmin(np.where(np.isfinite(err), err, np.inf), axis=1)]
        readings.append(np.where(np.isfinite(r), best, np.nan))
    a = np.asarray(readings, dtype=float).reshape(-1, 4)
    med, spread, count, top = [], [], [], []
    for j in range(4):
        col = a[:, j][np.isfinite(a[:, j])]
        count.append(len(col))
        if len(col) < MIN_FRAMES:
            med.append(float("nan"))
            spread.append(float("nan"))
            top.append(False)
            continue
        q1, q3 = np.percentile(col, [25, 75])
        med.append(float(np.median(col)))
        spread.append(float(q3 - q1))
        top.append(bool(med[-1] >= mp[j, -1] - MP_STEP_DEG))
    return CouplingFit(tuple(med), tuple(spread), tuple(float(x) for x in off), tuple(count),  # type: ignore[arg-type]
                       tuple(top))  # type: ignore[arg-type]


def apply_coupling(hand: HandProfile, fit: CouplingFit) -> tuple[HandProfile, list[str], list[str]]:
    """``hand`` with each fitted finger's ``coupling.<finger>.mp_from_pip`` set: (profile, changes, warnings)."""
    data = hand.model_dump(mode="python")
    coupling = data.get("coupling") or {}
    changes: list[str] = []
    warnings: list[str] = []
    for f, mp, spread, n, top, k in zip(LONG, fit.fist_mp_deg, fit.spread_deg, fit.frames, fit.at_limit,
                                        fit.mp_from_pip, strict=True):
        if not np.isfinite(mp):
            warnings.append(f"coupling: {f} has {n} fist frames with an outline reading (need {MIN_FRAMES}); kept")
            continue
        if mp < MIN_FIST_MP_DEG:
            warnings.append(f"coupling: {f} reads only {mp:.0f} deg of MP flexion in the fist (make a tight fist); "
                            "kept")
            continue
        if spread > MAX_SPREAD_DEG:
            warnings.append(f"coupling: {f}'s fist MP readings scatter by {spread:.0f} deg (hold the fist still); "
                            "kept")
            continue
        k = float(np.clip(k, *MP_FROM_PIP_RANGE))
        own = coupling.get(f) or {}
        coupling[f] = {"dip_from_pip": own.get("dip_from_pip"), "mp_from_pip": round(k, 3)}
        changes.append(f"{f} MP/PIP {'>= ' if top else ''}{k:.2f} (fist MP {mp:.0f} deg)")
    if changes:
        coupling["source"] = (f"glovedrv setup: mp_from_pip from the calibration fist's outline (PIP taken as "
                              f"{PIP_FIST_DEG:g} deg)")
        data["coupling"] = coupling
    return HandProfile.model_validate(data), changes, warnings


def step_coupling(frames: Sequence[Frame], open_mask: Sequence[bool], fist_mask: Sequence[bool], hand: HandProfile,
                  camera: CameraProfile, say: Callable[[str], None]) -> tuple[HandProfile, list[str]]:
    """Fit and apply the couplings from the capture's open-hand and fist holds, with a progress bar."""
    from glovedrv.features.frontend import FrontEnd
    from glovedrv.setup.wizard import progress_bar

    fe = FrontEnd(hand, camera)
    chosen = [(fr, bool(f)) for fr, o, f in zip(frames, open_mask, fist_mask, strict=True) if o or f]
    open_f: list[Features] = []
    fist_f: list[Features] = []
    with progress_bar(len(chosen), "coupling") as bar:
        for fr, is_fist in chosen:
            (fist_f if is_fist else open_f).append(fe.extract(fr))
            bar.update(1)
    fit = fit_coupling(open_f, fist_f, hand)
    out, changes, warnings = apply_coupling(hand, fit)
    for w in warnings:
        say(f"  warning: {w}")
    say("coupling: " + ("; ".join(changes) if changes else "no finger fitted; kept the profile's"))
    return out, warnings
