"""Hand step of setup: the hand model measured from the camera (docs/method.md §11, the thesis's future work).

What the user does: the open, flat hand, back to the camera (ArUco marker on the back of the hand,
tip markers on), the four fingers kept straight and swept slowly sideways -- left, centre, right --
for a few seconds. What is measured, per frame:

- the ArUco marker's pose is the hand frame (its known side length gives the metric scale);
- each visible tip marker's centre is back-projected along its camera ray onto the plane of the
  flat fingers (``z = base z`` in the hand frame) -- a point in the hand plane, mm.

Then, per long finger, the tip points of all frames lie on a circle about the finger's MP joint
(MP abduction of a straight finger turns it in the palm plane about its base): a circle fit gives
the **MP joint position** (centre) and the **finger's total length** base-to-tip (radius). The
thumb's tip does not sweep that way (at CM palmar 0 its CM radial axis runs along the thumb), so
its length is the distance from its tip in the flat frames to the CM joint placed by the
anthropometric template. Hand length and breadth follow from the middle finger's length and the
spread of the MP joints (Buchholz et al. 1992 ratios, :mod:`glovedrv.profile.scale`).

What cannot be recovered from a flat hand: how a finger's length divides into its three phalanges
(the split is taken from the starting profile's own ratios), the MP joints' depth below the back of
the hand, the rest splay angles and the palm outline (template, scaled). Capsule radii are measured
from the silhouette's width across the distal and middle phalanges where the finger stands free;
the proximal radius (fingers touch there) is scaled from them. See docs/setup.md.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.joints import FINGERS, LONG_FINGERS
from glovedrv.profile.models import HandProfile
from glovedrv.profile.scale import BASE_RATIOS, LENGTH_RATIOS, anthropometric_profile
from glovedrv.types import MarkerPose, MaskBuffer

log = logging.getLogger(__name__)

F64 = npt.NDArray[np.float64]
FITTED = ("axes", "circle")
WIDTH_BIAS_PX = 1.0  # a rasterised capsule's run is ~1 px wider than 2 r f / z (measured on renders)
SEGMENTS_FINGER = ("proximal", "middle", "distal")
SEGMENTS_THUMB = ("metacarpal", "proximal", "distal")
MIDDLE_LENGTH_PER_HAND_LENGTH = sum(LENGTH_RATIOS["middle"])  # middle finger base-to-tip / hand length
BASE_SPAN_PER_BREADTH = BASE_RATIOS["little"][0] - BASE_RATIOS["index"][0]  # index-to-little MP distance / breadth


@dataclass(frozen=True)
class Observation:
    """One frame's measurements: the hand pose, tip pixels (5, 2) (NaN = not seen), optional silhouette."""

    marker: MarkerPose
    tips_px: F64
    mask: MaskBuffer | None = None  # (h, w) 0/255 at the frame's resolution


@dataclass(frozen=True)
class MeasureSettings:
    min_frames: int = 4  # frames with a tip needed per finger ...
    min_frame_frac: float = 0.3  # ... and at least this share of the frames with a marker
    plausible_length: tuple[float, float] = (0.6, 1.6)  # fitted length / template length outside: rejected
    plausible_base_mm: float = 25.0  # fitted MP joint farther than this from the template's: rejected
    min_sweep_frac: float = 0.2  # tip points must spread over this x the finger length for a circle fit
    iterations: int = 2  # re-run with the updated breadth (it sets the plane height)


@dataclass
class FingerMeasurement:
    finger: str
    method: str  # "axes" (base = where the finger axes of all frames meet), "circle" (circle fit to the tips),
    # "template-base" (length from the tips to the template's base), "implausible" (fit rejected), "none"
    frames: int
    length_mm: float = float("nan")  # base-to-tip when flat
    base_xy_mm: tuple[float, float] | None = None
    fit_rms_mm: float = float("nan")
    sweep_deg: float = float("nan")
    radii_mm: dict[str, float] = field(default_factory=dict)  # measured segments only


@dataclass
class HandMeasurement:
    hand_length_mm: float
    hand_breadth_mm: float
    fingers: dict[str, FingerMeasurement]
    profile: HandProfile
    warnings: list[str] = field(default_factory=list)


# ------------------------------------------------------------------ geometry


def tip_points_hand(obs: Sequence[Observation], k: F64, dist: F64 | None, plane_z_mm: F64) -> list[F64]:
    """Per finger the (n_i, 2) hand-plane points of its visible tips; ``plane_z_mm`` (5,) per finger."""
    out: list[list[F64]] = [[] for _ in FINGERS]
    for o in obs:
        ok = np.all(np.isfinite(o.tips_px), axis=1)
        if not ok.any():
            continue
        px = o.tips_px[ok].reshape(-1, 1, 2)
        if dist is not None and np.any(dist != 0):
            und = cv2.undistortPoints(px, k, dist).reshape(-1, 2)
        else:
            und = (px.reshape(-1, 2) - k[:2, 2]) / [k[0, 0], k[1, 1]]
        rays = np.column_stack([und, np.ones(len(und))])  # camera frame directions
        r, t = o.marker.rotation, o.marker.position_mm
        d_h = rays @ r  # R^T d, row-wise
        o_h = -(r.T @ t)
        for j, f in enumerate(np.flatnonzero(ok)):
            dz = d_h[j, 2]
            if abs(dz) < 1e-6:
                continue
            s = (plane_z_mm[f] - o_h[2]) / dz
            if s <= 0:
                continue
            p = o_h + s * d_h[j]
            out[f].append(p[:2])
    return [np.array(v).reshape(-1, 2) for v in out]


def fit_circle(pts: F64) -> tuple[F64, float, float]:
    """Least-squares circle through (n, 2) points: centre (2,), radius, RMS residual (Kasa, then Gauss-Newton)."""
    x, y = pts[:, 0], pts[:, 1]
    a = np.column_stack([x, y, np.ones_like(x)])
    b = -(x * x + y * y)
    (dd, ee, ff), *_ = np.linalg.lstsq(a, b, rcond=None)
    c = np.array([-dd / 2, -ee / 2])
    r = math.sqrt(max(c @ c - ff, 1e-9))
    for _ in range(10):
        v = pts - c
        dn = np.hypot(v[:, 0], v[:, 1])
        res = dn - r
        jac = np.column_stack([-v[:, 0] / dn, -v[:, 1] / dn, -np.ones_like(dn)])
        step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
        c, r = c + step[:2], r + step[2]
        if np.abs(step).max() < 1e-6:
            break
    rms = float(np.sqrt(np.mean((np.hypot(*(pts - c).T) - r) ** 2)))
    return c, float(r), rms


def fit_circle_robust(pts: F64, trim: float = 3.0, rounds: int = 3) -> tuple[F64, float, float, int]:
    """:func:`fit_circle` after dropping points whose residual exceeds ``trim`` x the median absolute
    residual (a frame whose marker pose flipped, a mis-detected tip); returns also the points kept."""
    keep = np.ones(len(pts), bool)
    c, r, rms = fit_circle(pts)
    for _ in range(rounds):
        res = np.abs(np.hypot(*(pts - c).T) - r)
        mad = max(float(np.median(res[keep])), 0.2)
        new = res <= trim * 1.4826 * mad
        if new.sum() < 4 or np.array_equal(new, keep):
            break
        keep = new
        c, r, rms = fit_circle(pts[keep])
    return c, r, rms, int(keep.sum())


def backproject(px: F64, marker: MarkerPose, k: F64, z_mm: float) -> F64:
    """(n, 2) pixels (undistorted) -> (n, 2) hand-plane points at hand-frame height ``z_mm``."""
    und = (np.asarray(px, float).reshape(-1, 2) - k[:2, 2]) / [k[0, 0], k[1, 1]]
    d_h = np.column_stack([und, np.ones(len(und))]) @ marker.rotation
    o_h = -(marker.rotation.T @ marker.position_mm)
    s = (z_mm - o_h[2]) / np.where(np.abs(d_h[:, 2]) > 1e-9, d_h[:, 2], np.nan)
    return (o_h[None, :] + s[:, None] * d_h)[:, :2]


def _project(p_hand: F64, marker: MarkerPose, k: F64) -> F64:
    c = np.asarray(p_hand, float).reshape(-1, 3) @ marker.rotation.T + marker.position_mm
    return np.column_stack([k[0, 0] * c[:, 0] / c[:, 2] + k[0, 2], k[1, 1] * c[:, 1] / c[:, 2] + k[1, 2]])


def _run_at(mask: MaskBuffer, p: F64, normal: F64, max_px: float) -> tuple[float, float] | None:
    """(start, end) offsets (px) along ``normal`` of the mask run through ``p``; None if p is outside or the
    run leaves the +-max_px window (merged with a neighbour)."""
    s = np.arange(-max_px, max_px + 1e-9, 0.25)
    pts = p[None, :] + s[:, None] * normal[None, :]
    u = np.clip(np.rint(pts[:, 0]).astype(int), 0, mask.shape[1] - 1)
    v = np.clip(np.rint(pts[:, 1]).astype(int), 0, mask.shape[0] - 1)
    inside = mask[v, u] > 0
    mid = len(s) // 2
    if not inside[mid]:
        return None
    out = np.flatnonzero(~inside)
    before, after = out[out < mid], out[out > mid]
    if not len(before) or not len(after):
        return None
    return float(s[before[-1]] + 0.125), float(s[after[0]] - 0.125)


def axis_lines(obs: Sequence[Observation], k: F64, finger: int, base_xy: F64, z_mm: float,
               radius_mm: float, fractions: Sequence[float] = (0.45, 0.55, 0.65, 0.75, 0.85)) -> list[tuple[F64, F64]]:
    """Per frame with a mask and a visible tip: the finger's axis in the hand plane, as (point, unit direction).

    Cross-sections of the silhouette perpendicular to the guessed axis (``base_xy`` -> tip) at
    ``fractions`` of the way; their mid-points, back-projected, are fitted with a line.
    """
    out = []
    for o in obs:
        if o.mask is None or not np.all(np.isfinite(o.tips_px[finger])):
            continue
        tip = backproject(o.tips_px[finger], o.marker, k, z_mm)[0]
        ax = tip - base_xy
        ln = float(np.linalg.norm(ax))
        if not np.isfinite(ln) or ln < 1:
            continue
        ax /= ln
        nrm = np.array([-ax[1], ax[0]])
        centres = []
        for fr in fractions:
            q = base_xy + fr * ln * ax
            px = _project(np.array([[q[0], q[1], z_mm], [q[0] + nrm[0], q[1] + nrm[1], z_mm]]), o.marker, k)
            step = px[1] - px[0]
            px_per_mm = float(np.linalg.norm(step))
            run = _run_at(o.mask, px[0], step / px_per_mm, 1.6 * 2 * radius_mm * px_per_mm)
            if run is None or run[1] - run[0] > 1.5 * 2 * radius_mm * px_per_mm:
                continue
            c_px = px[0] + 0.5 * (run[0] + run[1]) * step / px_per_mm
            centres.append(backproject(c_px, o.marker, k, z_mm)[0])
        if len(centres) < 3:
            continue
        pts = np.array(centres)
        m = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - m)
        d = vt[0] if vt[0] @ ax > 0 else -vt[0]
        out.append((m, d))
    return out


def intersect_lines(lines: Sequence[tuple[F64, F64]]) -> F64 | None:
    """Least-squares point nearest to all 2-D lines (point, unit direction); None when they are near-parallel."""
    a = np.zeros((2, 2))
    b = np.zeros(2)
    for p, d in lines:
        n = np.eye(2) - np.outer(d, d)
        a += n
        b += n @ p
    if len(lines) < 3 or np.linalg.cond(a) > 1e4:
        return None
    return np.linalg.solve(a, b)


def _width_at(mask: MaskBuffer, p: F64, normal: F64, max_px: float) -> float:
    """Length (px) of the mask run through ``p`` along ``normal`` (:func:`_run_at`); NaN if p is outside or the
    run leaves the sampling window (merged with something)."""
    run = _run_at(mask, p, normal, max_px)
    return float("nan") if run is None else run[1] - run[0]


def segment_widths(obs: Sequence[Observation], k: F64, finger: int, base_xy: F64, tips: F64, split: F64,
                   z_mm: float, template_radii: F64) -> dict[str, float]:
    """Median measured radius (mm) of each segment of a long finger, where the silhouette shows it free.

    ``tips``: the finger's tip points (n, 2) in the same order as the observations that saw it.
    ``split``: (3,) fractions of the length for proximal, middle, distal.
    """
    bounds = np.concatenate([[0.0], np.cumsum(split)])
    mids = 0.5 * (bounds[:-1] + bounds[1:])
    got: list[list[float]] = [[], [], []]
    j = 0
    for o in obs:
        if not np.all(np.isfinite(o.tips_px[finger])):
            continue
        tip = tips[j]
        j += 1
        if o.mask is None:
            continue
        r, t = o.marker.rotation, o.marker.position_mm
        for s_i, m in enumerate(mids):
            q = base_xy + m * (tip - base_xy)
            ax = (tip - base_xy) / max(np.linalg.norm(tip - base_xy), 1e-9)
            nrm = np.array([-ax[1], ax[0]])
            p3 = np.array([q[0], q[1], z_mm])
            c0 = r @ p3 + t
            c1 = r @ (p3 + np.array([nrm[0], nrm[1], 0.0])) + t
            px0 = np.array([k[0, 0] * c0[0] / c0[2] + k[0, 2], k[1, 1] * c0[1] / c0[2] + k[1, 2]])
            px1 = np.array([k[0, 0] * c1[0] / c1[2] + k[0, 2], k[1, 1] * c1[1] / c1[2] + k[1, 2]])
            mm_per_px = 1.0 / max(np.linalg.norm(px1 - px0), 1e-9)
            dirn = (px1 - px0) * mm_per_px
            expect_px = 2 * template_radii[s_i] / mm_per_px
            w = _width_at(o.mask, px0, dirn, 1.6 * expect_px)
            if np.isfinite(w) and w < 1.5 * expect_px:
                got[s_i].append(0.5 * (w - WIDTH_BIAS_PX) * mm_per_px)
    return {SEGMENTS_FINGER[i]: float(np.median(v)) for i, v in enumerate(got) if len(v) >= 2}


# ------------------------------------------------------------------ the measurement


def _split(template: HandProfile, finger: str) -> F64:
    g = getattr(template.fingers, finger).lengths_mm
    names = SEGMENTS_THUMB if finger == "thumb" else SEGMENTS_FINGER
    v = np.array([getattr(g, n) for n in names], float)
    return v / v.sum()


def measure_hand(observations: Iterable[Observation], k: F64, template: HandProfile, *,
                 dist: F64 | None = None, name: str | None = None,
                 settings: MeasureSettings = MeasureSettings()) -> HandMeasurement:
    """Fit the hand model to the observations (see the module docstring); returns the new profile too.

    ``template`` supplies what a flat hand cannot show (segment split, depth, splay, marker and
    colour settings, ranges, synergies); it is typically the profile being set up.
    """
    obs = list(observations)
    side = template.hand
    sx = -1.0 if side == "left" else 1.0
    breadth = template.anthropometry.hand_breadth_mm
    length = template.anthropometry.hand_length_mm
    warnings: list[str] = []
    meas: dict[str, FingerMeasurement] = {}
    for _ in range(max(1, settings.iterations)):
        ref = anthropometric_profile(length, breadth, hand=side)
        plane_z = np.array([getattr(ref.fingers, f).base_mm[2] for f in FINGERS])
        pts = tip_points_hand(obs, k, dist, plane_z)
        meas = {}
        need = max(settings.min_frames, int(np.ceil(settings.min_frame_frac * len(obs))))
        for i, f in enumerate(FINGERS):
            p = pts[i]
            n = len(p)
            if n < need:
                meas[f] = FingerMeasurement(f, "none", n)
                continue
            tb = np.asarray(getattr(ref.fingers, f).base_mm[:2], float)
            t_len = float(sum(getattr(ref.fingers, f).lengths_mm.model_dump().values()))
            l_guess = float(np.median(np.hypot(*(p - tb).T)))
            spread = float(np.max(np.hypot(*(p[:, None] - p[None]).reshape(-1, 2).T)))
            if f != "thumb" and spread >= settings.min_sweep_frac * l_guess:
                c, r, rms, _kept = fit_circle_robust(p)
                method = "circle"
                rad = float(getattr(ref.fingers, f).radii_mm.middle)
                lines = axis_lines(obs, k, i, c, float(plane_z[i]), rad)
                c2 = intersect_lines(lines) if len(lines) >= settings.min_frames else None
                if c2 is not None and np.linalg.norm(c2 - c) < 0.3 * r:
                    c3 = intersect_lines(axis_lines(obs, k, i, c2, float(plane_z[i]), rad))
                    c = c3 if c3 is not None else c2
                    r = float(np.median(np.hypot(*(p - c).T)))
                    rms = float(np.sqrt(np.mean((np.hypot(*(p - c).T) - r) ** 2)))
                    method = "axes"
                ang = np.degrees(np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0]))
                sweep = float(np.ptp((ang - ang[0] + 180) % 360 - 180))
                lo, hi = settings.plausible_length
                if not (lo <= r / t_len <= hi) or np.hypot(*(c - tb)) > settings.plausible_base_mm:
                    meas[f] = FingerMeasurement(f, "implausible", n, r, (float(c[0]), float(c[1])), rms, sweep)
                else:
                    meas[f] = FingerMeasurement(f, method, n, r, (float(c[0]), float(c[1])), rms, sweep)
            else:
                meas[f] = FingerMeasurement(f, "template-base", n, l_guess, (float(tb[0]), float(tb[1])))
        mid = meas["middle"]
        if mid.method not in ("none", "implausible"):
            length = mid.length_mm / MIDDLE_LENGTH_PER_HAND_LENGTH
        else:  # the middle tip unseen (out of the image on a large hand): the other fitted fingers' median
            est = [m.length_mm / sum(LENGTH_RATIOS[f]) for f, m in meas.items()
                   if f in LONG_FINGERS and f != "middle" and m.method in FITTED]
            if est:
                length = float(np.median(est))
        if meas["index"].method in FITTED and meas["little"].method in FITTED:
            span = sx * (meas["little"].base_xy_mm[0] - meas["index"].base_xy_mm[0])  # type: ignore[index]
            if span > 0:
                breadth = span / BASE_SPAN_PER_BREADTH
    for f, m in meas.items():
        if m.method == "implausible":
            warnings.append(f"{f}: the fit gave length {m.length_mm:.0f} mm, MP joint at ({m.base_xy_mm[0]:.0f}, "  # type: ignore[index]
                            f"{m.base_xy_mm[1]:.0f}) mm -- implausible, kept the template's (tip marker mistaken "  # type: ignore[index]
                            "for something of its colour? check the background)")
        elif m.method == "none":
            warnings.append(f"{f}: its tip marker was seen in {m.frames} of {len(obs)} frames (need "
                            f"{max(settings.min_frames, int(np.ceil(settings.min_frame_frac * len(obs))))}); "
                            "kept the template's lengths")
        elif m.method == "template-base" and f != "thumb":
            warnings.append(f"{f}: the tip points barely moved; sweep the straight fingers sideways for a circle "
                            "fit (length measured to the template's MP joint)")
    prof = _build_profile(template, meas, length, breadth, obs, k, name)
    return HandMeasurement(length, breadth, meas, prof, warnings)


def _build_profile(template: HandProfile, meas: dict[str, FingerMeasurement], length: float, breadth: float,
                   obs: Sequence[Observation], k: F64, name: str | None) -> HandProfile:
    ref = anthropometric_profile(length, breadth, hand=template.hand)
    data = template.model_dump(mode="python")
    data["name"] = name or template.name
    data["anthropometry"] = {"hand_length_mm": round(length, 2), "hand_breadth_mm": round(breadth, 2),
                             "source": "measured from the camera by `glovedrv setup --measure-hand` "
                                       "(finger lengths and MP joints fitted; split, depth and palm scaled "
                                       "from Buchholz et al. 1992 ratios)"}
    data["palm"] = ref.palm.model_dump(mode="python")
    plane_z = {f: getattr(ref.fingers, f).base_mm[2] for f in FINGERS}
    for f in FINGERS:
        g = data["fingers"][f]
        rg = getattr(ref.fingers, f)
        m = meas[f]
        names = SEGMENTS_THUMB if f == "thumb" else SEGMENTS_FINGER
        split = _split(template, f)
        if m.method in ("none", "implausible"):
            total = float(sum(getattr(rg.lengths_mm, n) for n in names))
        else:
            total = m.length_mm
        g["lengths_mm"] = {n: round(float(total * split[i]), 2) for i, n in enumerate(names)}
        base = list(rg.base_mm)
        if m.method in FITTED and m.base_xy_mm is not None:
            base[0], base[1] = m.base_xy_mm
        g["base_mm"] = [round(float(v), 2) for v in base]
        radii = {n: float(getattr(rg.radii_mm, n)) for n in names}
        if f in LONG_FINGERS and m.method in FITTED and m.base_xy_mm is not None:
            tips = tip_points_hand(obs, k, None, np.full(5, plane_z[f]))[FINGERS.index(f)]
            tr = np.array([radii[n] for n in names])
            got = segment_widths(obs, k, FINGERS.index(f), np.asarray(m.base_xy_mm), tips, split, plane_z[f], tr)
            m.radii_mm = dict(got)
            if got:
                kf = float(np.median([got[n] / radii[n] for n in got]))
                radii = {n: got.get(n, radii[n] * kf) for n in names}
        g["radii_mm"] = {n: round(float(v), 2) for n, v in radii.items()}
    data["tables"] = None
    return HandProfile.model_validate(data)
