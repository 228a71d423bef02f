"""The coupling step of ``glovedrv setup``'s calibration: each long finger's own MP vs PIP coupling from
the calibration capture's fist (docs/setup.md, "Per-finger coupling").

In the fist the tips are hidden, but the marker gives the hand's pose in millimetres, so the outline
can be read in the hand frame: how far each finger's strip reaches past its knuckle
(``Features.finger_reach_mm``). A curled finger reaches about its PIP knuckle, ``L1 cos(MP)`` plus the
finger's radius, so the reach says the fist's MP flexion and hardly anything else (the middle and
distal phalanges fold back under the proximal one):

1. **offset** -- per finger, the median over the open-hand holds of measured minus predicted reach of
   the flat finger (:class:`glovedrv.temporal.outline.OutlineModel`): what segmentation and the
   model's capsules leave off (a few mm); :data:`FIST_OFFSET_SHARE` of it is taken off the fist's
   readings (part of the open hand's offset is the tip marker, which is not skin);
2. **fist MP** -- per fist frame and finger, the MP (over the finger's ``mp_flex`` range, step
   :data:`MP_STEP_DEG`) whose predicted reach at PIP :data:`PIP_FIST_DEG` comes closest to the
   corrected reading; the prediction is the farthest of the finger's own capsules and its neighbours'
   at their readings (refined together a few times), and where several MP values explain the reading
   (a neighbour or the knuckle covers the strip) the reading is their median. A strip into which the
   thumb's seen tip reaches about as far as the reading is not read in that frame (the thumb may lie
   across the knuckle). The median over the fist hold's frames;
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
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from glovedrv.features.aruco import camera_matrix
from glovedrv.features.outline import FingerSectors, plane_points
from glovedrv.joints import DIP, MP_FLEX, PIP
from glovedrv.limits import limit_arrays
from glovedrv.profile.models import MP_FROM_PIP_RANGE, CameraProfile, HandProfile
from glovedrv.synergy import dip_ratios
from glovedrv.types import Features, Frame

if TYPE_CHECKING:
    from glovedrv.temporal.outline import OutlineModel

log = logging.getLogger(__name__)

LONG = ("index", "middle", "ring", "little")
ROWS = (1, 2, 3, 4)
PIP_FIST_DEG = 100.0  # the fist the calibration asks for: a tight fist (real hands' fists: PIP 95-110)
MP_STEP_DEG = 0.5
MIN_FRAMES = 5
MIN_FIST_MP_DEG = 20.0
MAX_SPREAD_DEG = 15.0  # interquartile range of the per-frame fist MP readings
START_MP_DEG = 60.0  # the neighbours' MP before the first pass
NEIGHBOUR_PASSES = 3
TIE_MM = 0.5
THUMB_MARGIN_MM = 5.0  # a seen thumb tip this close below a strip's reading may be what it reads
# share of the open hand's reach offset taken off the fist's readings: the open strip ends short of the
# model's fingertip partly because the tip marker is not skin, which a fist's knuckle edge does not have
# (rendered fists of the development hands read 55-80 % of their open hands' offset)
FIST_OFFSET_SHARE = 0.6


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


def _reach(f: Features, camera: CameraProfile, sectors: FingerSectors, tip_radius_mm: float,
           ) -> npt.NDArray[np.float64] | None:
    """(4,) a frame's long-finger readings; NaN where the thumb's seen tip (its marker, ``tip_radius_mm``)
    reaches into the strip as far as the reading (in a fist the thumb can lie across a finger's knuckle)."""
    if f.marker is None or f.finger_reach_mm is None:
        return None
    r = np.asarray(f.finger_reach_mm, dtype=float)[1:].copy()
    if bool(f.tip_visible[0]):
        k = camera_matrix(camera, f.image_size[0])
        xy = plane_points(np.asarray(f.tips_px[0:1], dtype=float), f.marker.rotation, f.marker.position_mm,
                          k[0, 0], k[1, 1], k[0, 2], k[1, 2])
        if np.isfinite(xy).all():
            for j, row in enumerate(ROWS):
                along, across = sectors.along_across(xy[0], row)
                if abs(float(across)) < sectors.half_width_mm[row] + tip_radius_mm and \
                        float(along) + tip_radius_mm >= r[j] - THUMB_MARGIN_MM:
                    r[j] = np.nan
    return r


def _fist_mp(model: OutlineModel, cand: npt.NDArray[np.float64], mp: npt.NDArray[np.float64],
             target_mm: npt.NDArray[np.float64], rotation: npt.NDArray[np.float64],
             position_mm: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """(4,) one fist frame's MP reading per long finger. A strip's predicted reach is the farthest of the
    finger's own candidate and its neighbours' capsules at their current readings (a curled little
    finger's strip also holds the ring finger's knuckle), so the readings are refined together,
    :data:`NEIGHBOUR_PASSES` times. Where several MP values explain the reading within :data:`TIE_MM`
    (the neighbours' capsules, or the knuckle's own sphere, cover the strip), the reading is their median."""
    own = model.own_reach(ROWS, cand, rotation, position_mm)  # (4, n)
    cur = np.full(4, START_MP_DEG)
    pose = np.zeros((5, 4))
    pose[1:, PIP], pose[1:, DIP] = cand[:, 0, PIP], cand[:, 0, DIP]
    mask = ~np.eye(4, dtype=bool)
    for _ in range(NEIGHBOUR_PASSES):
        pose[1:, MP_FLEX] = cur
        strips = model.hand_reach(pose, rotation, position_mm)[1:, 1:]  # (finger, strip)
        other = np.where(mask, strips, -np.inf).max(axis=0)
        err = np.abs(np.maximum(own, other[:, None]) - target_mm[:, None])
        err = np.where(np.isfinite(err), err, np.inf)
        ok = err <= err.min(axis=1, keepdims=True) + TIE_MM
        cur = np.array([float(np.median(mp[j][ok[j]])) for j in range(4)])
    return cur


def fit_coupling(open_features: Sequence[Features], fist_features: Sequence[Features], hand: HandProfile,
                 camera: CameraProfile) -> CouplingFit:
    """Each long finger's fist MP from the outline's reach (module docstring), for the geometry of ``hand``."""
    from glovedrv.temporal.outline import OutlineModel

    model = OutlineModel(hand)
    tip_r = float(hand.markers.tips.radius_mm)

    def reach(f: Features) -> npt.NDArray[np.float64] | None:
        return _reach(f, camera, model.sectors, tip_r)

    flat = np.zeros((4, 1, 4))
    offsets = []
    for f in open_features:
        r = reach(f)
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
        r = reach(f)
        if r is not None:
            best = _fist_mp(model, cand, mp, r - FIST_OFFSET_SHARE * off, f.marker.rotation, f.marker.position_mm)  # type: ignore[union-attr]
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
    fit = fit_coupling(open_f, fist_f, hand, camera)
    out, changes, warnings = apply_coupling(hand, fit)
    for w in warnings:
        say(f"  warning: {w}")
    say("coupling: " + ("; ".join(changes) if changes else "no finger fitted; kept the profile's"))
    return out, warnings
