"""Marker-colour step of setup: learn each fingertip marker's HSV range under the user's lighting.

The user shows the open hand, back to the camera, all five tip markers in view (the same frames
the hand-measuring step uses). Per frame:

1. the back-of-hand ArUco marker gives the hand pose; the current profile's open hand, projected
   at that pose, says roughly where each tip marker is (``expected_tips_px``);
2. every saturated, not-too-dark pixel is given to the marker whose nominal hue
   (``markers.tips.<finger>.color_bgr``) is nearest (circular hue distance, at most
   ``max_hue_dist``) -- a nearest-centroid split that survives large lighting shifts as long as
   the colours keep their order around the hue circle;
3. per finger, the connected blob of its class nearest the expected tip (within
   ``search_radius_mm`` at the marker's distance, of a plausible size for a tip marker) is the
   marker; its pixels eroded by one (the anti-aliased rim is a skin/marker mix) are its samples.

From all frames' samples (:func:`learn_range`): hue = circular mean, bounds = the
``[pct, 100 - pct]`` percentiles of the hue offsets about it, widened by ``hue_margin`` (the
range may wrap past 0/179: red, magenta); value lower bound = the ``pct`` percentile minus a
margin, saturation lower bound the same but at most half the median saturation (specular
highlights desaturate glossy markers where the light catches them, differently in each pose) and at
least ``sat_floor``; upper bounds 255 (more light only brightens a marker). OpenCV HSV
units: H 0..179, S and V 0..255. Overlaps between learned ranges (and the skin colour falling in
a range) are reported by :func:`overlaps` / :func:`skin_conflicts`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.joints import FINGERS
from glovedrv.profile.models import HandProfile, HsvRange
from glovedrv.types import BGRBuffer, MarkerPose

log = logging.getLogger(__name__)

HsvPixels = npt.NDArray[np.uint8]  # (N, 3) OpenCV HSV samples
_K3 = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class ColorSettings:
    min_sat: int = 70  # candidate marker pixels: S >= this ...
    min_val: int = 40  # ... and V >= this
    max_hue_dist: int = 30  # a pixel farther than this from every nominal hue belongs to no marker
    search_radius_mm: float = 45.0  # the blob must lie this close (in the hand plane) to the expected tip
    pct: float = 0.5  # percentile cut at each end of the sample distribution
    hue_margin: int = 4
    sat_margin: int = 10
    sat_frac: float = 0.5  # the S lower bound is at most this x the median S of the samples ...
    sat_floor: int = 60  # ... and at least this
    val_margin: int = 15
    min_samples: int = 40  # per finger over all frames, else the step fails for that finger
    keep_recall: float = 0.995  # tightening the S / V lower bounds keeps at least this share of the samples
    surround_px: tuple[int, int] = (3, 5)  # the ring around each marker blob sampled as "not this marker"


@dataclass(frozen=True)
class LearnedColor:
    """One finger's learned range and the evidence behind it."""

    finger: str
    hsv_range: HsvRange | None  # None when too few samples were found
    samples: int  # pixels used
    frames: int  # frames in which the marker blob was found
    hue_center: float = float("nan")


@dataclass
class ColorReport:
    colors: dict[str, LearnedColor]
    frames_used: int
    warnings: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return all(c.hsv_range is not None for c in self.colors.values())

    def missing(self) -> list[str]:
        return [f for f, c in self.colors.items() if c.hsv_range is None]


def nominal_hues(hand: HandProfile) -> npt.NDArray[np.int32]:
    """(5,) OpenCV hue of each finger's nominal marker colour."""
    bgr = np.array([[getattr(hand.markers.tips, f).color_bgr for f in FINGERS]], np.uint8)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)[0, :, 0].astype(np.int32)


def hue_distance(h: npt.ArrayLike, ref: npt.ArrayLike) -> npt.NDArray[np.int32]:
    """Circular distance on OpenCV's 0..179 hue circle (broadcasting)."""
    d = np.abs(np.asarray(h, np.int32) - np.asarray(ref, np.int32)) % 180
    return np.minimum(d, 180 - d)


def classify_nearest(hsv: npt.NDArray[np.uint8], hues: npt.ArrayLike, s: ColorSettings,
                     skin_hue: int | None = None) -> npt.NDArray[np.int8]:
    """(h, w) int8: index of the nearest nominal hue for saturated, bright-enough pixels; -1 elsewhere.

    With ``skin_hue`` the skin is one more class (so skin pixels near a yellow or red marker's hue
    go to the skin, not the marker); its pixels are -1 too.
    """
    h = hsv[..., 0].astype(np.int16)
    refs = [int(x) for x in np.asarray(hues).ravel()] + ([int(skin_hue)] if skin_hue is not None else [])
    d = np.stack([hue_distance(h, x) for x in refs], axis=0)
    cls = np.argmin(d, axis=0).astype(np.int8)
    ok = (hsv[..., 1] >= s.min_sat) & (hsv[..., 2] >= s.min_val) & (d.min(axis=0) <= s.max_hue_dist)
    ok &= cls < len(refs) - (1 if skin_hue is not None else 0)
    cls[~ok] = -1
    return cls


def skin_hue(hand: HandProfile) -> int:
    return int(cv2.cvtColor(np.uint8([[hand.skin.color_bgr]]), cv2.COLOR_BGR2HSV)[0, 0, 0])


def expected_tips_px(hand: HandProfile, marker: MarkerPose, k: npt.NDArray[np.float64],
                     abd_deg: float = 0.0) -> npt.NDArray[np.float64]:
    """(5, 2) pixels where the profile's flat open hand would put its tips at ``marker``'s pose."""
    from glovedrv.kinematics import HandGeometry, forward

    a = np.zeros((1, 5, 4))
    a[0, 1:, 1] = abd_deg
    tips = forward(a, HandGeometry.from_profile(hand))[0, :, 3]
    cam = tips @ marker.rotation.T + marker.position_mm
    return np.stack([k[0, 0] * cam[:, 0] / cam[:, 2] + k[0, 2], k[1, 1] * cam[:, 1] / cam[:, 2] + k[1, 2]], axis=1)


def marker_blobs(image: BGRBuffer, hand: HandProfile, marker: MarkerPose, k: npt.NDArray[np.float64],
                 s: ColorSettings = ColorSettings()) -> list[npt.NDArray[np.uint8] | None]:
    """Per finger the (h, w) 0/255 mask of its marker blob's core pixels in ``image``, or None."""
    exp = expected_tips_px(hand, marker, k)
    z = max(marker.distance_mm, 50.0)
    f = math.sqrt(k[0, 0] * k[1, 1])
    r_px = f * hand.markers.tips.radius_mm / z
    search_px = f * s.search_radius_mm / z
    hgt, wid = image.shape[:2]
    x0, y0 = (max(0, int(v)) for v in np.floor(np.nanmin(exp, axis=0) - search_px - r_px))
    x1, y1 = int(min(wid, np.ceil(np.nanmax(exp[:, 0]) + search_px + r_px))), \
        int(min(hgt, np.ceil(np.nanmax(exp[:, 1]) + search_px + r_px)))
    full: list[npt.NDArray[np.uint8] | None] = [None] * 5
    if x1 - x0 < 3 or y1 - y0 < 3:
        return full
    hsv = cv2.cvtColor(image[y0:y1, x0:x1], cv2.COLOR_BGR2HSV)
    cls = classify_nearest(hsv, nominal_hues(hand), s, skin_hue(hand))
    exp = exp - [x0, y0]
    a_min, a_max = 0.15 * math.pi * r_px**2, 2.5 * math.pi * (r_px + 1.5) ** 2
    out: list[npt.NDArray[np.uint8] | None] = []
    for i in range(5):
        m = (cls == i).astype(np.uint8) * 255
        n, lab, stats, cent = cv2.connectedComponentsWithStats(m, connectivity=8)
        best, best_d = -1, float("inf")
        for j in range(1, n):
            area = stats[j, cv2.CC_STAT_AREA]
            if not a_min <= area <= a_max:
                continue
            d = float(np.hypot(*(cent[j] - exp[i])))
            if d < best_d and d <= search_px:
                best, best_d = j, d
        if best < 0:
            out.append(None)
            continue
        blob = (lab == best).astype(np.uint8) * 255
        core = cv2.erode(blob, _K3)
        out.append(core if cv2.countNonZero(core) >= 3 else blob)
    for i, m in enumerate(out):
        if m is not None:
            full[i] = np.zeros((hgt, wid), np.uint8)
            full[i][y0:y1, x0:x1] = m  # type: ignore[index]
    return full


def learn_range(samples: HsvPixels, s: ColorSettings = ColorSettings()) -> tuple[HsvRange, float]:
    """Robust HSV range of ``samples`` (N, 3) and its hue centre (see the module docstring)."""
    hsv = np.asarray(samples, np.float64).reshape(-1, 3)
    ang = hsv[:, 0] * (2 * math.pi / 180.0)
    centre = (math.degrees(math.atan2(np.sin(ang).mean(), np.cos(ang).mean())) / 2.0) % 180.0
    off = (hsv[:, 0] - centre + 90.0) % 180.0 - 90.0
    lo_o, hi_o = np.percentile(off, [s.pct, 100.0 - s.pct])
    h_lo = int(math.floor(centre + lo_o - s.hue_margin)) % 180
    h_hi = int(math.ceil(centre + hi_o + s.hue_margin)) % 180
    if hi_o - lo_o + 2 * s.hue_margin >= 179:
        h_lo, h_hi = 0, 179
    # specular highlights desaturate a glossy marker wherever the light catches it, which differs from
    # pose to pose: the lower saturation bound also reaches down to sat_frac x the median
    s_lo = int(max(s.sat_floor, min(np.percentile(hsv[:, 1], s.pct) - s.sat_margin,
                                    s.sat_frac * np.median(hsv[:, 1]))))
    v_lo = int(max(0, np.percentile(hsv[:, 2], s.pct) - s.val_margin))
    return HsvRange(low=[h_lo, s_lo, v_lo], high=[h_hi, 255, 255]), centre


def tighten(r: HsvRange, marker_px: HsvPixels, surround_px: HsvPixels, s: ColorSettings = ColorSettings()
            ) -> tuple[HsvRange, float, float]:
    """Raise the S and V lower bounds of ``r`` to reject as many ``surround_px`` (what lies around the
    markers: skin, background, other fingers) as possible while keeping ``keep_recall`` of ``marker_px``.

    Returns the new range and the share of surround pixels it accepts before / after.
    """
    m = np.asarray(marker_px).reshape(-1, 3)
    n = np.asarray(surround_px).reshape(-1, 3)
    before = float(in_range(n, r).mean()) if len(n) else 0.0
    if not len(n) or before == 0.0:
        return r, before, before
    m = m[in_range(m, r)]
    n = n[in_range(n, r)]
    q = np.arange(0.0, 100.0 * (1 - s.keep_recall) * 4 + 1e-9, 0.25)
    s_c = np.unique(np.maximum(np.floor(np.percentile(m[:, 1], q)).astype(int), r.low[1]))
    v_c = np.unique(np.maximum(np.floor(np.percentile(m[:, 2], q)).astype(int), r.low[2]))
    best = (before, 1.0, r.low[1], r.low[2])
    ms, mv, ns, nv = m[:, 1][:, None], m[:, 2][:, None], n[:, 1][:, None], n[:, 2][:, None]
    rec = ((ms >= s_c[None, :])[:, :, None] & (mv >= v_c[None, :])[:, None, :]).mean(axis=0)  # (S, V)
    acc = ((ns >= s_c[None, :])[:, :, None] & (nv >= v_c[None, :])[:, None, :]).mean(axis=0) * len(n)
    total = len(surround_px)
    for i, j in zip(*np.nonzero(rec >= s.keep_recall), strict=True):
        cand = (float(acc[i, j] / total), -float(rec[i, j]), int(s_c[i]), int(v_c[j]))
        if cand[:2] < (best[0], -best[1]):
            best = (cand[0], -cand[1], cand[2], cand[3])
    out = HsvRange(low=[r.low[0], best[2], best[3]], high=list(r.high))
    return out, before, best[0]


def learn_colors(frames: Iterable[tuple[BGRBuffer, MarkerPose | None]], hand: HandProfile,
                 k: npt.NDArray[np.float64], s: ColorSettings = ColorSettings()) -> ColorReport:
    """Learn all five ranges from ``(image, marker pose)`` pairs (frames without a marker are skipped)."""
    parts: list[list[HsvPixels]] = [[] for _ in FINGERS]
    around: list[HsvPixels] = []
    seen = np.zeros(5, int)
    used = 0
    k_in = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * s.surround_px[0] + 1,) * 2)
    k_out = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * s.surround_px[1] + 1,) * 2)
    for image, marker in frames:
        if marker is None:
            continue
        used += 1
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        blobs = marker_blobs(image, hand, marker, k, s)
        any_blob = np.zeros(image.shape[:2], np.uint8)
        ring = np.zeros(image.shape[:2], np.uint8)
        for i, blob in enumerate(blobs):
            if blob is not None:
                parts[i].append(hsv[blob > 0])
                seen[i] += 1
                any_blob |= cv2.dilate(blob, k_in)
                ring |= cv2.dilate(blob, k_out)
        around.append(hsv[(ring > 0) & (any_blob == 0)])
    surround = np.concatenate(around) if around else np.zeros((0, 3), np.uint8)
    colors: dict[str, LearnedColor] = {}
    for i, f in enumerate(FINGERS):
        px = np.concatenate(parts[i]) if parts[i] else np.zeros((0, 3), np.uint8)
        if len(px) < s.min_samples:
            colors[f] = LearnedColor(f, None, int(len(px)), int(seen[i]))
            continue
        rng, centre = learn_range(px, s)
        rng, _, _ = tighten(rng, px, surround, s)
        colors[f] = LearnedColor(f, rng, int(len(px)), int(seen[i]), centre)
    rep = ColorReport(colors, used)
    hues = nominal_hues(hand)
    for i in range(5):
        for j in range(i + 1, 5):
            if hue_distance(hues[i], hues[j]) < 2 * s.hue_margin + 4:
                rep.warnings.append(f"the nominal marker colours of {FINGERS[i]} and {FINGERS[j]} are nearly the "
                                    f"same hue ({hues[i]} vs {hues[j]}): give each finger a distinct colour")
    for f in rep.missing():
        rep.warnings.append(f"{f}: marker not found in any frame (is it on, in view and of the colour "
                            f"{getattr(hand.markers.tips, f).color_bgr} BGR?)")
    learned = {f: c.hsv_range for f, c in colors.items() if c.hsv_range is not None}
    rep.warnings += [f"marker colours of {a} and {b} overlap (hue {ra.low[0]}..{ra.high[0]} vs "
                     f"{rb.low[0]}..{rb.high[0]}): use more distinct markers or better light"
                     for a, b, ra, rb in overlaps(learned)]
    rep.warnings += [f"{f}: the skin colour {hand.skin.color_bgr} BGR falls in its marker range" for f in
                     skin_conflicts(learned, hand.skin.color_bgr)]
    return rep


def _hue_set(r: HsvRange) -> set[int]:
    lo, hi = r.low[0], r.high[0]
    return set(range(lo, hi + 1)) if lo <= hi else set(range(lo, 180)) | set(range(0, hi + 1))


def ranges_overlap(a: HsvRange, b: HsvRange) -> bool:
    """True when some HSV value lies in both ranges (hue wrap-around honoured)."""
    if not _hue_set(a) & _hue_set(b):
        return False
    return all(max(a.low[c], b.low[c]) <= min(a.high[c], b.high[c]) for c in (1, 2))


def overlaps(ranges: dict[str, HsvRange]) -> list[tuple[str, str, HsvRange, HsvRange]]:
    names = [f for f in FINGERS if f in ranges]
    return [(a, b, ranges[a], ranges[b]) for i, a in enumerate(names) for b in names[i + 1:]
            if ranges_overlap(ranges[a], ranges[b])]


def in_range(hsv: npt.NDArray[np.uint8], r: HsvRange) -> npt.NDArray[np.bool_]:
    """Boolean mask of ``hsv`` (..., 3) pixels inside ``r`` (hue wrap-around honoured)."""
    h, sat, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    lo, hi = r.low, r.high
    hue_ok = (h >= lo[0]) & (h <= hi[0]) if lo[0] <= hi[0] else (h >= lo[0]) | (h <= hi[0])
    return hue_ok & (sat >= lo[1]) & (sat <= hi[1]) & (v >= lo[2]) & (v <= hi[2])


def skin_conflicts(ranges: dict[str, HsvRange], skin_bgr: list[int]) -> list[str]:
    """Fingers whose range contains the skin colour, or the skin colour at 60 % / 140 % brightness."""
    tones = np.clip(np.array([[np.asarray(skin_bgr, float) * k for k in (0.6, 1.0, 1.4)]]), 0, 255).astype(np.uint8)
    hsv = cv2.cvtColor(tones, cv2.COLOR_BGR2HSV)[0]
    return [f for f, r in ranges.items() if in_range(hsv, r).any()]


def apply_colors(hand: HandProfile, ranges: dict[str, HsvRange]) -> HandProfile:
    """A copy of ``hand`` with ``markers.tips.<finger>.hsv_range`` set for each finger in ``ranges``."""
    tips = hand.markers.tips
    upd = {f: getattr(tips, f).model_copy(update={"hsv_range": r}) for f, r in ranges.items()}
    markers = hand.markers.model_copy(update={"tips": tips.model_copy(update=upd)})
    return hand.model_copy(update={"markers": markers})


class PixelScore:
    """Per-finger pixel counts of learned ranges against labelled frames (tests and tools/bench_setup.py).

    ``add`` takes a frame's HSV image, its per-pixel marker labels (finger row, -1 elsewhere), the hand
    mask and the HSV of the frame before noise (to tell the specular glint apart). Recall is scored on
    each marker's eroded core, without the glint (``recall``) and with it (``recall_all``); precision on
    the hand: pixels a range claims outside its own marker's dilated area count against it.
    """

    KERNEL = np.ones((3, 3), np.uint8)

    def __init__(self, ranges: dict[str, HsvRange]) -> None:
        self.ranges = ranges
        self.hit, self.core, self.hit_all, self.all, self.false_pos, self.claimed = (np.zeros(5) for _ in range(6))

    def add(self, hsv: npt.NDArray[np.uint8], labels: npt.NDArray[np.int8], hand_mask: npt.NDArray[np.bool_],
            clean_hsv: npt.NDArray[np.uint8]) -> None:
        for i, f in enumerate(FINGERS):
            mine = (labels == i).astype(np.uint8)
            core = cv2.erode(mine, self.KERNEL) > 0
            near = cv2.dilate(mine, self.KERNEL, iterations=2) > 0
            inr = in_range(hsv, self.ranges[f])
            if core.any():
                # the renderer's specular highlight (colour washed toward white) is scored apart: no single
                # hue box can claim it without claiming its neighbours' hues
                glint = core & (clean_hsv[..., 1] < 0.6 * np.median(clean_hsv[..., 1][core]))
                self.hit[i] += np.count_nonzero(inr & core & ~glint)
                self.core[i] += np.count_nonzero(core & ~glint)
                self.hit_all[i] += np.count_nonzero(inr & core)
                self.all[i] += np.count_nonzero(core)
            self.false_pos[i] += np.count_nonzero(inr & hand_mask & ~near)
            self.claimed[i] += np.count_nonzero(inr & hand_mask)

    @property
    def recall(self) -> npt.NDArray[np.float64]:
        return self.hit / np.maximum(self.core, 1)

    @property
    def recall_all(self) -> npt.NDArray[np.float64]:
        return self.hit_all / np.maximum(self.all, 1)

    @property
    def precision(self) -> npt.NDArray[np.float64]:
        return 1 - self.false_pos / np.maximum(self.claimed, 1)

