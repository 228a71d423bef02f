"""Hand silhouette: segmentation (skin colour model and/or background subtraction) and the
docs/method.md §7/§9 features (area, convex-hull perimeter, aspect ratio).

:func:`silhouette_features` is a pure function of a mask and an exact marker pose; the
table generator calls it on rendered masks, the front end on segmented ones, so both sides
of a table look-up measure the same way.

Pixel conventions (docs/frontend.md): a mask pixel ``(u, v)`` is the unit square centred on
``(u, v)``. The hull is taken over pixel centres, so its perimeter is that of the silhouette
shrunk by half a pixel; ``+ pi`` (the Minkowski sum with a disc of radius 1/2) restores it and
makes the figure nearly independent of the mask's resolution. Likewise h1 + h2 and w1 + w2
get ``+ 1`` (half a pixel on each side).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.errors import UsageError
from glovedrv.types import MaskBuffer, SilhouetteFeatures

log = logging.getLogger(__name__)

Outline = npt.NDArray[np.int32]  # (k, 1, 2) a contour as cv2.findContours gives it, pixel x, y

_EMPTY = SilhouetteFeatures(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float("nan"))


@dataclass(frozen=True)
class HullGeometry:
    """What the aspect-ratio construction (eq. 4.1-4.2) found; for the overlay and tests.

    All points in the mask's pixel coordinates.
    """

    hull_px: npt.NDArray[np.float64]  # (k, 2) hull vertices (pixel centres)
    center_px: npt.NDArray[np.float64]  # (2,) projected marker centre
    x_dir: npt.NDArray[np.float64]  # (2,) unit image direction of the marker's x axis
    y_dir: npt.NDArray[np.float64]  # (2,) unit image direction of the marker's y axis
    h_points_px: npt.NDArray[np.float64]  # (2, 2) farthest hull points each side of the x-axis line
    w_points_px: npt.NDArray[np.float64]  # (2, 2) farthest hull points each side of the y-axis line
    h_px: float  # h1 + h2 (+1 px), uncorrected
    w_px: float  # w1 + w2 (+1 px), uncorrected


def _axis_dirs(rotation: npt.NDArray[np.float64], c_cam: npt.NDArray[np.float64], fx: float, fy: float,
               cx: float, cy: float) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64],
                                               npt.NDArray[np.float64]]:
    """Projected marker centre and the image directions of the marker's x and y axes there.

    Uses the exact derivative of the projection at the centre (the tangent of the projected
    axis line), so no point needs to lie in front of the camera but the centre.
    """
    z = c_cam[2]
    center = np.array([fx * c_cam[0] / z + cx, fy * c_cam[1] / z + cy])
    out = []
    for k in (0, 1):
        d = rotation[:, k]
        # d/ds of (fx (X + s dX) / (Z + s dZ)) at s = 0
        du = fx * (d[0] * z - c_cam[0] * d[2]) / (z * z)
        dv = fy * (d[1] * z - c_cam[1] * d[2]) / (z * z)
        n = math.hypot(du, dv)
        out.append(np.array([du / n, dv / n]) if n > 1e-12 else np.array([1.0, 0.0] if k == 0 else [0.0, -1.0]))
    return center, out[0], out[1]


def _cos_pitch_roll(rotation: npt.NDArray[np.float64]) -> tuple[float, float]:
    """|cos pitch|, |cos roll| of geometry.rotation_to_rpy_deg, without the degree round trip.

    m = diag(1,-1,-1) R = Rz(yaw) Rx(pitch) Ry(roll): m[2,1] = sin pitch, and
    (m[2,0], m[2,2]) = cos pitch (-sin roll, cos roll).
    """
    m20, m21, m22 = rotation[2, 0] * -1.0, rotation[2, 1] * -1.0, rotation[2, 2] * -1.0
    sp = min(1.0, max(-1.0, m21))
    cp = math.sqrt(max(0.0, 1.0 - sp * sp))
    r = math.hypot(m20, m22)
    cr = abs(m22) / r if r > 1e-12 else 1.0
    return cp, cr


def hull_geometry(mask: MaskBuffer, rotation: npt.ArrayLike, position_mm: npt.ArrayLike,
                  marker_center_mm: npt.ArrayLike, fx: float, fy: float, cx: float, cy: float,
                  outline: npt.NDArray[np.int32] | None = None) -> tuple[int, HullGeometry | None]:
    """Pixel count and the hull / h-w construction of ``mask``; ``(0, None)`` for an empty mask.

    ``outline``: the mask's outer contour when the caller has it (:meth:`Segmenter.finish_outlined`: the one
    contour of a single component, ``CHAIN_APPROX_SIMPLE``), so it is not traced again."""
    count = cv2.countNonZero(mask)
    if count == 0:
        return 0, None
    if outline is not None:
        pts = outline
    else:  # the hull of the outer contours' pixels is the hull of all pixels, ~20x cheaper to get
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        pts = contours[0] if len(contours) == 1 else np.concatenate(contours)
    hull = cv2.convexHull(pts).reshape(-1, 2).astype(np.float64)
    r = np.asarray(rotation, dtype=np.float64)
    c_cam = r @ np.asarray(marker_center_mm, dtype=np.float64) + np.asarray(position_mm, dtype=np.float64)
    if c_cam[2] <= 0:
        raise ValueError(f"marker centre is behind the camera (z = {c_cam[2]:.1f} mm)")
    center, xd, yd = _axis_dirs(r, c_cam, fx, fy, cx, cy)
    rel = hull - center
    # distance from the x-axis line: along its normal; from the y-axis line likewise
    dh = rel @ np.array([-xd[1], xd[0]])
    dw = rel @ np.array([-yd[1], yd[0]])
    ih = (int(np.argmax(dh)), int(np.argmin(dh)))
    iw = (int(np.argmax(dw)), int(np.argmin(dw)))
    # a silhouette entirely on one side of the line still spans max - min (h1 + h2 with h2 < 0)
    h = float(dh[ih[0]] - dh[ih[1]]) + 1.0
    w = float(dw[iw[0]] - dw[iw[1]]) + 1.0
    return count, HullGeometry(hull, center, xd, yd, hull[list(ih)], hull[list(iw)], h, w)


def silhouette_features(mask: MaskBuffer, rotation: npt.ArrayLike, position_mm: npt.ArrayLike,
                        marker_center_mm: npt.ArrayLike, fx: float, fy: float, cx: float, cy: float,
                        *, pixel_scale: float = 1.0,
                        outline: npt.NDArray[np.int32] | None = None) -> SilhouetteFeatures:
    """docs/method.md §7 and §9 features of a hand silhouette.

    :param mask: (h, w) uint8, non-zero = hand.
    :param rotation: (3, 3) hand -> camera rotation.
    :param position_mm: (3,) hand-frame origin in the camera frame, mm.
    :param marker_center_mm: (3,) ArUco marker centre in the hand frame, mm; its camera z is the
        "distance" of the normalisations and its axes draw the h / w lines.
    :param fx, fy, cx, cy: pinhole intrinsics in the mask's pixel units.
    :param pixel_scale: size of one mask pixel in output pixels (2 for a half-resolution mask of
        a full-resolution frame), so ``*_px`` figures are in the frame's pixels.
    :param outline: the mask's outer contour if already traced (see :func:`hull_geometry`); same features.
    :returns: area (px, px*d^2, mm^2), hull perimeter (px, px*d, mm), h1+h2, w1+w2 (px) and
        aspect = (h / |cos pitch|) / (w / |cos roll|). An empty mask gives zeros and NaN aspect.
    """
    count, g = hull_geometry(mask, rotation, position_mm, marker_center_mm, fx, fy, cx, cy, outline)
    if g is None:
        return _EMPTY
    r = np.asarray(rotation, dtype=np.float64)
    d = float((r[2] @ np.asarray(marker_center_mm, dtype=np.float64)) + float(np.asarray(position_mm)[2]))
    s = float(pixel_scale)
    area_px = count * s * s
    per_px = (cv2.arcLength(g.hull_px.astype(np.float32).reshape(-1, 1, 2), True) + math.pi) * s
    cp, cr = _cos_pitch_roll(r)
    height = g.h_px / max(cp, 1e-6)
    width = g.w_px / max(cr, 1e-6)
    return SilhouetteFeatures(
        area_px=area_px,
        area_norm=area_px * d * d,
        area_mm2=count * d * d / (fx * fy),
        hull_perimeter_px=per_px,
        perimeter_norm=per_px * d,
        perimeter_mm=per_px / s * d / math.sqrt(fx * fy),
        height_px=g.h_px * s,
        width_px=g.w_px * s,
        aspect=float(height / width),
    )


# ---------------------------------------------------------------- segmentation

@dataclass(frozen=True)
class SegmentationSettings:
    """How the hand silhouette is segmented (docs/frontend.md).

    ``mode``: ``color`` (skin colour model from the profile), ``background`` (difference from a
    learned background image) or ``both`` (pixels passing either test; use ``and`` for both tests).
    """

    mode: str = "color"
    hue_tol: int = 14  # OpenCV hue units (0..179) around the skin hue
    sat_tol: float = 0.55  # saturation range: skin S x (1 -/+ sat_tol)
    val_min: int = 35  # darker pixels are not skin (shadow, background)
    bg_threshold: int = 30  # max |frame - background| over channels, 0..255
    open_px: int = 0  # morphological opening kernel (0 = off)
    close_px: int = 0  # morphological closing kernel (0 = off); it also bridges gaps between fingers
    fill_holes_px: float = 12.0  # holes in the hand smaller than this (processing pixels) are noise: filled
    keep: str = "marker"  # which component: "marker" (the one under the marker, else largest), "largest", "all"
    edge_refine: bool = True  # re-decide the boundary pixels by local colour unmixing (removes threshold bias)
    edge_window_px: int = 5  # box for the local inside / outside colour means (processing pixels)
    edge_min_contrast: float = 12.0  # below this inside/outside colour distance the threshold result stays
    edge_alpha: float = 0.5  # a boundary pixel is hand when the hand covers at least this share of it

    def __post_init__(self) -> None:
        if self.mode not in ("color", "background", "both", "and"):
            raise UsageError(f"front end setting segmentation.mode={self.mode!r}: use color, background, both or and")
        if self.keep not in ("marker", "largest", "all"):
            raise UsageError(f"front end setting segmentation.keep={self.keep!r}: use marker, largest or all")


def skin_hsv_range(color_bgr: Any, s: SegmentationSettings) -> tuple[tuple[int, int, int], tuple[int, int, int], bool]:
    """(low, high, wraps) HSV bounds around a skin colour; hue wraps around red when needed."""
    h, sat, _ = (int(v) for v in cv2.cvtColor(np.uint8([[color_bgr]]), cv2.COLOR_BGR2HSV)[0, 0])
    s_lo = int(max(0, sat * (1 - s.sat_tol)))
    s_hi = int(min(255, sat * (1 + s.sat_tol) + 10))
    h_lo, h_hi = h - s.hue_tol, h + s.hue_tol
    wraps = h_lo < 0 or h_hi > 179
    return (h_lo % 180, s_lo, s.val_min), (h_hi % 180, s_hi, 255), wraps


def in_hsv_range(hsv: npt.NDArray[np.uint8], low: tuple[int, int, int], high: tuple[int, int, int],
                 wraps: bool) -> MaskBuffer:
    """cv2.inRange with hue wrap-around (low hue > high hue means ``H >= low or H <= high``)."""
    if not wraps:
        return cv2.inRange(hsv, low, high)
    a = cv2.inRange(hsv, low, (179, high[1], high[2]))
    b = cv2.inRange(hsv, (0, low[1], low[2]), high)
    return cv2.bitwise_or(a, b)


class Segmenter:
    """Hand mask at the processing resolution: skin and/or foreground, plus the marker pixels."""

    def __init__(self, skin_bgr: Any, settings: SegmentationSettings | None = None) -> None:
        self.settings = settings or SegmentationSettings()
        self._low, self._high, self._wraps = skin_hsv_range(skin_bgr, self.settings)
        self.background: npt.NDArray[np.uint8] | None = None  # BGR at the processing resolution
        s = self.settings
        self._close = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (s.close_px, s.close_px)) if s.close_px else None
        self._open = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (s.open_px, s.open_px)) if s.open_px else None

    def set_background(self, bgr_small: npt.NDArray[np.uint8] | None) -> None:
        self.background = None if bgr_small is None else bgr_small.copy()

    def raw_mask(self, bgr_small: npt.NDArray[np.uint8], hsv_small: npt.NDArray[np.uint8],
                 roi: tuple[int, int, int, int] | None = None, out: MaskBuffer | None = None) -> MaskBuffer:
        """Pixels of hand colour and/or differing from the background (before clean-up).

        ``roi`` (``x0, y0, x1, y1``): test only that rectangle; the mask is zero elsewhere. ``out``
        (with ``roi``): a (h, w) uint8 buffer, already zero outside ``roi``, to write the mask into.
        """
        bg = self.background
        if bg is not None and bg.shape != bgr_small.shape:
            bg = None
        if roi is not None:
            x0, y0, x1, y1 = roi
            if out is None or out.shape != bgr_small.shape[:2]:
                out = np.zeros(bgr_small.shape[:2], np.uint8)
            out[y0:y1, x0:x1] = self._raw(bgr_small[y0:y1, x0:x1], hsv_small[y0:y1, x0:x1],
                                          None if bg is None else bg[y0:y1, x0:x1])
            return out
        return self._raw(bgr_small, hsv_small, bg)

    def _raw(self, bgr: npt.NDArray[np.uint8], hsv: npt.NDArray[np.uint8],
             bg: npt.NDArray[np.uint8] | None) -> MaskBuffer:
        s = self.settings
        masks = []
        if s.mode in ("color", "both", "and"):
            masks.append(in_hsv_range(hsv, self._low, self._high, self._wraps))
        if s.mode in ("background", "both", "and"):
            if bg is None:
                if s.mode == "background":
                    raise UsageError("front end: segmentation.mode=background needs a background image "
                                     "(FrontEnd.learn_background or settings background_image)")
            else:
                diff = cv2.absdiff(bgr, bg)
                fg = cv2.threshold(cv2.max(cv2.max(diff[..., 0], diff[..., 1]), diff[..., 2]), s.bg_threshold, 255,
                                   cv2.THRESH_BINARY)[1]
                masks.append(fg)
        mask = masks[0]
        if len(masks) == 2:
            mask = cv2.bitwise_and(*masks) if s.mode == "and" else cv2.bitwise_or(*masks)
        return mask

    def finish(self, raw: MaskBuffer, bgr_small: npt.NDArray[np.uint8], extra: MaskBuffer | None = None,
               seed_px: tuple[float, float] | None = None) -> MaskBuffer:
        """``extra``: pixels that are hand whatever their colour (marker pixels); ``seed_px``:
        the projected marker centre (processing resolution) that picks the hand component."""
        return self.finish_outlined(raw, bgr_small, extra, seed_px)[0]

    def finish_outlined(self, raw: MaskBuffer, bgr_small: npt.NDArray[np.uint8], extra: MaskBuffer | None = None,
                        seed_px: tuple[float, float] | None = None) -> tuple[MaskBuffer, Outline | None]:
        """:meth:`finish`, and the kept component's outer contour (``keep: all`` or an empty mask: None)."""
        s = self.settings
        mask = raw if extra is None else cv2.bitwise_or(raw, extra)
        if self._open is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._open)
        if self._close is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._close)
        if s.edge_refine:
            mask = refine_edges(bgr_small, mask, s.edge_window_px, s.edge_min_contrast, s.edge_alpha)
        if s.keep == "all":
            return mask, None
        return keep_component_outlined(mask, seed_px if s.keep == "marker" else None, s.fill_holes_px)

    def __call__(self, bgr_small: npt.NDArray[np.uint8], hsv_small: npt.NDArray[np.uint8],
                 extra: MaskBuffer | None = None, seed_px: tuple[float, float] | None = None) -> MaskBuffer:
        """The hand mask in one call: :meth:`raw_mask` then :meth:`finish`."""
        return self.finish(self.raw_mask(bgr_small, hsv_small), bgr_small, extra, seed_px)


_K3 = np.ones((3, 3), np.uint8)


def refine_edges(bgr: npt.NDArray[np.uint8], mask: MaskBuffer, window: int = 5, min_contrast: float = 12.0,
                 alpha: float = 0.5) -> MaskBuffer:
    """Re-decide the pixels along the mask boundary by unmixing their colour.

    A boundary pixel's colour is taken as a mix ``a * inside + (1 - a) * outside`` of the mean
    colours of the sure-inside and sure-outside pixels near it; it is hand when ``a >= 0.5``, i.e.
    when the hand covers at least half of it. This removes the bias of a fixed colour threshold
    (which keeps pixels that are only partly skin) whatever the background, and costs ~0.2 ms
    on a 320x240 mask since only a bounding box of the hand is filtered.
    """
    x, y, w, h = cv2.boundingRect(mask)
    if w == 0 or h == 0:
        return mask
    pad = window
    H, W = mask.shape
    x0, y0, x1, y1 = max(0, x - pad), max(0, y - pad), min(W, x + w + pad), min(H, y + h + pad)
    m = mask[y0:y1, x0:x1]
    img = bgr[y0:y1, x0:x1]
    inner = cv2.erode(m, _K3)
    outer_m = cv2.dilate(m, _K3)
    band = cv2.subtract(outer_m, inner)
    pts = cv2.findNonZero(band)  # x, y of each, in row-major order (~5x cheaper than np.nonzero)
    if pts is None:
        return mask
    pts = pts.reshape(-1, 2)
    xs, ys = pts[:, 0], pts[:, 1]
    flat = ys * (x1 - x0) + xs
    # reference colours from the rings just inside and just outside the band (a shaded rim,
    # a vignetted wall: the nearest pixels are the ones the boundary pixel is a mix of)
    ring_in = cv2.subtract(inner, cv2.erode(inner, _K3))
    ring_out = cv2.subtract(cv2.dilate(outer_m, _K3), outer_m)
    ksz = (window, window)
    # one 4-channel box sum per ring: B, G, R of the ring's pixels and 255 x their count (alpha); integer
    # sums (at most window^2 x 255, which 16 bits hold for windows up to 15) are exact and half float32's size
    img4 = cv2.cvtColor(img, cv2.COLOR_BGR2BGRA)
    depth = cv2.CV_16U if window * window * 255 <= 65535 else cv2.CV_32F

    def box(ring: npt.NDArray[np.uint8]) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        b4 = cv2.boxFilter(cv2.bitwise_and(img4, img4, mask=ring), depth, ksz, normalize=False)
        b4 = np.take(b4.reshape(-1, 4), flat, axis=0).astype(np.float32)
        n = b4[:, 3] * (1.0 / 255.0)
        return n, b4[:, :3] / np.maximum(n, 1)[:, None]

    n_in, s_in = box(ring_in)
    n_out, s_out = box(ring_out)
    d = s_in - s_out
    dd = (d * d).sum(axis=1)
    ok = (n_in > 0.5) & (n_out > 0.5) & (dd >= min_contrast * min_contrast)
    col = np.take(img4.reshape(-1, 4), flat, axis=0)[:, :3].astype(np.float32)
    a = ((col - s_out) * d).sum(axis=1) / np.maximum(dd, 1e-6)
    out = mask.copy()
    sub = out[y0:y1, x0:x1]
    sub[ys[ok], xs[ok]] = np.where(a[ok] >= alpha, 255, 0).astype(np.uint8)
    return out


def keep_component(mask: MaskBuffer, seed_px: tuple[float, float] | None, fill_holes_px: float = 0.0) -> MaskBuffer:
    """The connected component under ``seed_px`` (else the largest), its holes smaller than
    ``fill_holes_px`` pixels filled (noise), larger ones (between touching fingers) kept."""
    return keep_component_outlined(mask, seed_px, fill_holes_px)[0]


def keep_component_outlined(mask: MaskBuffer, seed_px: tuple[float, float] | None,
                            fill_holes_px: float = 0.0) -> tuple[MaskBuffer, Outline | None]:
    """:func:`keep_component` and the kept component's outer contour (None for an empty mask).

    The contour is the one ``cv2.findContours(result, RETR_EXTERNAL, CHAIN_APPROX_SIMPLE)`` traces: the
    result's pixels all lie inside it (the component, its filled holes, and islands in its kept holes), and a
    border is traced from the same first pixel through the same neighbours whatever lies outside it."""
    contours, hier = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return mask, None
    outer = [i for i in range(len(contours)) if hier[0, i, 3] < 0]
    pick = -1
    if seed_px is not None and len(outer) > 1:
        pt = (float(seed_px[0]), float(seed_px[1]))
        for i in outer:
            if cv2.pointPolygonTest(contours[i], pt, False) >= 0:
                pick = i
                break
    if pick < 0:
        pick = outer[0] if len(outer) == 1 else max(outer, key=lambda i: cv2.contourArea(contours[i]))
    keep = np.zeros(mask.shape, np.uint8)
    cv2.drawContours(keep, contours, pick, 255, -1)
    holes = [i for i in range(len(contours)) if hier[0, i, 3] == pick]
    big = [contours[i] for i in holes if cv2.contourArea(contours[i]) >= fill_holes_px]
    outline = contours[pick]
    if len(big) == len(holes):
        return cv2.bitwise_and(keep, mask), outline  # no hole to fill: the component as segmented
    if not big:
        return keep, outline
    hole_area = np.zeros(mask.shape, np.uint8)
    cv2.drawContours(hole_area, big, -1, 255, -1)
    return cv2.bitwise_and(keep, cv2.bitwise_or(mask, cv2.bitwise_not(hole_area))), outline
