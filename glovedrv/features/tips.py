"""Fingertip colour markers: per-finger HSV thresholds, blobs on the processing-resolution
image, spurious-blob rejection, and a sub-pixel centre from the full-resolution frame.

Per finger the HSV range comes from the profile (``markers.tips.<finger>.hsv_range``, set by
``glovedrv setup``) or is derived from ``color_bgr``: hue +- ``hue_tol``, saturation at least
``sat_frac`` of the colour's, value at least ``val_frac`` of it (shading only darkens).

Blob rejection: with the marker pose known, a tip disc of radius ``r_mm`` at a distance within
``marker z +- depth_range_mm`` has a known pixel radius range; blobs whose area falls outside
it are dropped. Among the rest, the blob nearest the finger's previous tip wins (within
``track_px``), else the largest. A tip is visible only when a blob is kept, and a blob is kept
only when enough of its disc shows (``min_fraction`` of the disc of its enclosing circle, or of
the nearest plausible disc), so a sliver peeking past an occluder counts as hidden.

Centre: the moments centroid of the full-resolution in-range pixels around the blob; when the
blob is clearly cut (by an occluder or the image border), the enclosing circle's centre, which
is the disc's centre whenever more than half of the disc shows.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.features.denoise import Prepared
from glovedrv.features.silhouette import in_hsv_range
from glovedrv.joints import FINGERS
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.types import MarkerPose

log = logging.getLogger(__name__)

_K5 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))

HsvBounds = tuple[tuple[int, int, int], tuple[int, int, int], bool]  # low, high, hue wraps


@dataclass(frozen=True)
class TipSettings:
    hue_tol: int = 10  # derived ranges: hue +- this (OpenCV units, 0..179)
    sat_frac: float = 0.55  # derived ranges: S >= this x the colour's S
    val_frac: float = 0.25  # derived ranges: V >= this x the colour's V
    depth_range_mm: float = 160.0  # tips lie within marker z +- this
    min_fraction: float = 0.35  # visible when the blob covers at least this share of its disc
    cut_fill: float = 0.80  # fill of the enclosing circle below which the blob counts as cut
    min_fill: float = 0.40  # blobs filling less of their enclosing circle are not tip markers
    track_px: float = 40.0  # prefer the blob within this of the previous tip (full-res px)
    min_area_px: float = 12.0  # absolute floor (full-res px) when no marker pose is known
    min_support: float = 0.10  # share of the ring around a blob that must be skin (it sits on a fingertip)
    min_arc: float = 0.45  # share of the blob outline on its enclosing circle (discs ~1, squares ~0.2)
    max_candidates: int = 3  # blobs per finger examined closely, best first


@dataclass(frozen=True)
class TipResult:
    tips_px: npt.NDArray[np.float64]  # (5, 2) full-res pixels, NaN where hidden
    visible: npt.NDArray[np.bool_]  # (5,)
    blobs: npt.NDArray[np.uint8]  # accepted tip blobs (filled), processing resolution


def derive_hsv_range(color_bgr: list[int] | tuple[int, ...], s: TipSettings) -> HsvBounds:
    h, sat, val = (int(v) for v in cv2.cvtColor(np.uint8([[list(color_bgr)]]), cv2.COLOR_BGR2HSV)[0, 0])
    lo = (h - s.hue_tol) % 180
    hi = (h + s.hue_tol) % 180
    return (lo, int(sat * s.sat_frac), int(val * s.val_frac)), (hi, 255, 255), lo > hi


class TipDetector:
    """Replaceable tips stage: ``detect(prepared, marker, prev_tips) -> TipResult``."""

    def __init__(self, hand: HandProfile, camera: CameraProfile, settings: TipSettings | None = None) -> None:
        self.settings = settings or TipSettings()
        self.radius_mm = hand.markers.tips.radius_mm
        self.ranges: list[HsvBounds] = []
        for f in FINGERS:
            m = getattr(hand.markers.tips, f)
            if m.hsv_range is not None:
                lo, hi = tuple(m.hsv_range.low), tuple(m.hsv_range.high)
                self.ranges.append((lo, hi, lo[0] > hi[0]))  # type: ignore[arg-type]
            else:
                self.ranges.append(derive_hsv_range(m.color_bgr, self.settings))
        self.f_px = math.sqrt(camera.intrinsics.fx * camera.intrinsics.fy)
        self.cam_width = camera.width

    def _radius_bounds(self, marker: MarkerPose | None, width: int) -> tuple[float, float]:
        """Plausible tip disc radius range in full-res pixels."""
        f = self.f_px * width / self.cam_width
        if marker is None:
            return math.sqrt(self.settings.min_area_px / math.pi), f * self.radius_mm / 60.0
        z = marker.distance_mm
        d = self.settings.depth_range_mm
        return f * self.radius_mm / (z + d), f * self.radius_mm / max(z - d, 40.0)

    def detect(self, prep: Prepared, marker: MarkerPose | None,
               prev_tips: npt.NDArray[np.float64] | None = None,
               support: npt.NDArray[np.uint8] | None = None,
               blobs_out: npt.NDArray[np.uint8] | None = None,
               support_box: tuple[int, int, int, int] | None = None) -> TipResult:
        """``support``: the hand-colour mask at processing resolution (skin); a tip marker sits on a
        fingertip, so a blob with no skin around it is rejected. ``blobs_out``: an all-zero (h, w)
        uint8 buffer (processing resolution) to draw :attr:`TipResult.blobs` into instead of a new one.
        ``support_box`` (``x0, y0, x1, y1``, processing px; with ``support``): the only part of the frame
        that was processed (the front end's tracking ROI: ``support`` and ``prep.hsv`` are zero outside it);
        the tips are searched inside it only, and blobs are drawn inside it only."""
        st = self.settings
        k = prep.scale
        r_lo, r_hi = self._radius_bounds(marker, prep.full.shape[1])
        a_min = max(st.min_fraction * math.pi * r_lo * r_lo, st.min_area_px) / (k * k)  # small-image px
        a_max = 1.3 * math.pi * (r_hi + k) ** 2 / (k * k)
        tips = np.full((5, 2), np.nan)
        vis = np.zeros(5, dtype=bool)
        blobs = blobs_out if blobs_out is not None and blobs_out.shape == prep.hsv.shape[:2] else \
            np.zeros(prep.hsv.shape[:2], np.uint8)
        hsv, off = prep.hsv, (0, 0)
        prev_xy = prev_tips.tolist() if prev_tips is not None else None
        if support is not None:
            # tip markers touch skin: search the bounding box of the hand-coloured pixels only
            lx, ly, hx, hy = support_box if support_box is not None else (0, 0, *support.shape[::-1])
            bx, by, bw, bh = cv2.boundingRect(support[ly:hy, lx:hx])
            if bw == 0 or bh == 0:
                return TipResult(tips, vis, blobs)
            bx, by = bx + lx, by + ly
            mg = int(math.ceil(r_hi / k)) + 3
            x0, y0 = max(lx, bx - mg), max(ly, by - mg)
            hsv, off = prep.hsv[y0:min(hy, by + bh + mg), x0:min(hx, bx + bw + mg)], (x0, y0)
        for i in range(5):
            lo, hi, wraps = self.ranges[i]
            m = in_hsv_range(hsv, lo, hi, wraps)
            # contours, not connectedComponents: ~20x cheaper on these sparse masks
            contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=off)
            cands = []
            others = []  # marker-coloured blobs too small/odd for a tip: still hand pixels if on the hand
            for c in contours:
                area = cv2.contourArea(c) + 0.5 * cv2.arcLength(c, True) + 1.0  # ~ pixel count
                if not a_min <= area <= a_max:
                    if 2.0 <= area <= a_max:
                        others.append(c)
                    continue
                (ex, ey), er = cv2.minEnclosingCircle(c)
                fill = area / (math.pi * (er + 0.5) ** 2)
                if fill < st.min_fill:
                    others.append(c)
                    continue  # bars, rings, slivers, clutter: not a disc nor most of one
                near = False
                if prev_xy is not None:
                    px, py = prev_xy[i]
                    if math.isfinite(px) and math.isfinite(py):  # the centre in full-resolution pixels
                        near = math.hypot(ex * k + (k - 1) / 2.0 - px, ey * k + (k - 1) / 2.0 - py) <= st.track_px
                cands.append(((near, fill >= st.cut_fill, area), c))  # tracked, then whole discs, then larger
            cands.sort(key=lambda kc: kc[0], reverse=True)
            others += [c for _, c in cands[st.max_candidates:]]
            for n, (_, c) in enumerate(cands[: st.max_candidates]):
                if support is not None and self._support(c, support) < st.min_support:
                    continue
                found = self._refine(prep, i, cv2.boundingRect(c), r_lo)
                if found is not None:
                    tips[i] = found
                    vis[i] = True
                    cv2.drawContours(blobs, [c], 0, 255, -1)
                    others += [c2 for _, c2 in cands[n + 1: st.max_candidates]]
                    break
                others.append(c)
            if support is not None:
                # a marker partly hidden (or a sliver) is no visible tip, but its pixels are hand
                for c in others:
                    if self._support(c, support) >= st.min_support:
                        cv2.drawContours(blobs, [c], 0, 255, -1)
        return TipResult(tips, vis, blobs)

    @staticmethod
    def _support(c: npt.NDArray[np.int32], support: npt.NDArray[np.uint8]) -> float:
        """Share of a ring (2 px wide) around the blob that is hand colour."""
        x, y, w, h = cv2.boundingRect(c)
        H, W = support.shape
        x0, y0, x1, y1 = max(0, x - 3), max(0, y - 3), min(W, x + w + 3), min(H, y + h + 3)
        blob = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.drawContours(blob, [c], 0, 255, -1, offset=(-x0, -y0))
        ring = cv2.subtract(cv2.dilate(blob, _K5), blob)
        n = cv2.countNonZero(ring)
        return cv2.countNonZero(cv2.bitwise_and(ring, support[y0:y1, x0:x1])) / n if n else 0.0

    def _refine(self, prep: Prepared, i: int, stat: tuple[int, int, int, int],
                r_lo: float) -> npt.NDArray[np.float64] | None:
        """Sub-pixel centre from the full-resolution pixels around one blob, or None when too little shows."""
        k = prep.scale
        x, y, w, h = stat
        pad = 2
        H, W = prep.full.shape[:2]
        x0, y0 = max(0, (x - pad) * k), max(0, (y - pad) * k)
        x1, y1 = min(W, (x + w + pad) * k), min(H, (y + h + pad) * k)
        roi = prep.full[y0:y1, x0:x1]
        hsv = cv2.cvtColor(roi, cv2.COLOR_BGR2HSV)
        lo, hi, wraps = self.ranges[i]
        m = in_hsv_range(hsv, lo, hi, wraps)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        c = max(contours, key=cv2.contourArea)
        blob = np.zeros(m.shape, np.uint8)  # (zeros_like costs several times more at this size)
        cv2.drawContours(blob, [c], 0, 255, -1)  # filled: a specular highlight is no hole in the marker
        mom = cv2.moments(blob, True)
        area = mom["m00"]
        if area <= 0:
            return None
        pts = c.reshape(-1, 2).astype(np.float64)
        bx, by, bw, bh = cv2.boundingRect(c)
        touches_border = x0 + bx <= 0 or y0 + by <= 0 or x0 + bx + bw >= W or y0 + by + bh >= H
        if touches_border:
            gx, gy = pts[:, 0] + x0, pts[:, 1] + y0
            inner = (gx > 0) & (gy > 0) & (gx < W - 1) & (gy < H - 1)
            # cut by the image border: the circle through the outline away from the border
            arc = pts[inner]
            fit = fit_circle(arc) if len(arc) >= 8 else None
            if fit is None:
                return None
            ex, ey, er = fit
        else:
            (ex, ey), er = cv2.minEnclosingCircle(c)
            arc = pts
        tol = max(1.0, 0.1 * er)
        on_arc = np.abs(np.hypot(arc[:, 0] - ex, arc[:, 1] - ey) - er) <= tol
        if np.count_nonzero(on_arc) < self.settings.min_arc * len(on_arc):
            return None  # corners, straight sides: a coloured object, not a (partly hidden) disc
        r_edge = er + 0.5  # pixel centres -> pixel edges
        if area < self.settings.min_fraction * math.pi * max(r_edge, r_lo) ** 2:
            return None  # a sliver: counts as hidden
        fill = area / (math.pi * r_edge * r_edge)
        if touches_border or fill < self.settings.cut_fill:
            # partly hidden: the centre of the circle through the visible arc (the moments
            # centroid of a cut disc lies off its centre)
            fit = fit_circle(arc[on_arc]) if int(on_arc.sum()) >= 8 else None
            if fit is not None and 0.7 * er <= fit[2] <= 1.5 * er:
                ex, ey = fit[0], fit[1]
            return np.array([ex + x0, ey + y0])
        return np.array([mom["m10"] / area + x0, mom["m01"] / area + y0])


def fit_circle(pts: npt.NDArray[np.float64]) -> tuple[float, float, float] | None:
    """Least-squares (Kasa) circle through ``(n, 2)`` points: (cx, cy, r), or None if degenerate.

    Minimises ``sum (x^2 + y^2 + d x + e y + f)^2`` over the centred points through its 3x3 normal
    equations, solved in plain floats (several times cheaper than ``lstsq`` on a disc's outline; the
    same circle to ~1e-9 px on arcs; collinear points, whose normal matrix is singular, give None).
    """
    m = pts.mean(axis=0)
    q = pts - m
    a = np.empty((len(q), 3))
    a[:, :2] = q
    a[:, 2] = 1.0
    b = -(q * q).sum(axis=1)
    (s00, s01, s02), (_, s11, s12), (_, _, s22) = (a.T @ a).tolist()
    t0, t1, t2 = (a.T @ b).tolist()
    # Cramer's rule on the symmetric 3x3 system
    c00, c01, c02 = s11 * s22 - s12 * s12, s02 * s12 - s01 * s22, s01 * s12 - s02 * s11
    det = s00 * c00 + s01 * c01 + s02 * c02
    if not abs(det) > 1e-12 * (abs(s00) + abs(s11) + abs(s22)) ** 3:
        return None  # collinear (or fewer than three distinct points)
    c11, c12, c22 = s00 * s22 - s02 * s02, s01 * s02 - s00 * s12, s00 * s11 - s01 * s01
    d = (c00 * t0 + c01 * t1 + c02 * t2) / det
    e = (c01 * t0 + c11 * t1 + c12 * t2) / det
    f = (c02 * t0 + c12 * t1 + c22 * t2) / det
    cx, cy = -d / 2.0, -e / 2.0
    r2 = cx * cx + cy * cy - f
    if not math.isfinite(r2) or r2 <= 0:
        return None
    return float(cx + m[0]), float(cy + m[1]), float(math.sqrt(r2))
