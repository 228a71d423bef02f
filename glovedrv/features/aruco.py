"""The back-of-hand ArUco marker: detection (ROI near the last position first, then the full
frame) and the hand frame's pose from it (``solvePnP`` with ``SOLVEPNP_IPPE_SQUARE``).

The marker's own axes are the hand axes (docs/conventions.md): its top edge (corners 0 -> 1 in
OpenCV's order) runs along hand +x on the finger side (+y), its face normal is hand +z.
The profile's ``markers.aruco.center_mm`` places the marker centre in the hand frame, so the
hand origin is ``t_marker - R @ center_mm``.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.errors import ProfileError, UsageError
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.types import MarkerPose

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MarkerSettings:
    roi_margin: float = 0.9  # ROI = corners' bounding box grown by this x its size on each side
    roi_min_px: int = 48  # ... and at least this many pixels on each side
    lead_margin: float = 0.35  # first, the box moved on by the last step, grown by this x its size + the step ...
    lead_min_px: int = 12  # ... and at least this many pixels (0 margin: search only the ROI above)
    corner_refine: str = "edges"  # edges (line fit to the square's sides) | subpix | contour | apriltag | none
    thresh_window_px: int = 11  # adaptive-threshold window of the fast pass (the fallback pass tries 3..23)
    ambiguity_ratio: float = 1.6  # IPPE: prefer the pose nearer the last one when errors are this close
    refine_lm: bool = True  # refine both IPPE poses by Levenberg-Marquardt
    edge_method: str = "crossing"  # edge location: mid-level "crossing" (robust to blur) or "area" (exact if sharp)

    def __post_init__(self) -> None:
        if self.edge_method not in ("crossing", "area"):
            raise UsageError(f"front end setting marker.edge_method={self.edge_method!r}: use crossing or area")
        if self.corner_refine not in (*_REFINE, "edges"):
            raise UsageError(f"front end setting marker.corner_refine={self.corner_refine!r}: "
                             f"use edges or one of {', '.join(_REFINE)}")


_LM = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 5, 1e-6)  # converges in 2-3 steps from IPPE

_REFINE = {
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
    "none": cv2.aruco.CORNER_REFINE_NONE,
}


def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    code = getattr(cv2.aruco, name, None)
    if not name.startswith("DICT_") or not isinstance(code, int):
        raise ProfileError(f"unknown ArUco dictionary {name!r} (e.g. DICT_4X4_50)", key="markers.aruco.dictionary")
    return cv2.aruco.getPredefinedDictionary(code)


def camera_matrix(camera: CameraProfile, width: int | None = None) -> npt.NDArray[np.float64]:
    """3x3 intrinsics; scaled when the frame is ``width`` pixels wide instead of the profile's."""
    i = camera.intrinsics
    k = 1.0 if width is None else width / camera.width
    return np.array([[i.fx * k, 0.0, (i.cx + 0.5) * k - 0.5], [0.0, i.fy * k, (i.cy + 0.5) * k - 0.5],
                     [0.0, 0.0, 1.0]])


def refine_corners_edges(gray: npt.NDArray[np.uint8], corners: npt.ArrayLike, n_modules: int = 6, n_t: int = 16,
                         iters: int = 1, max_shift_px: float = 3.0,
                         method: str = "crossing") -> npt.NDArray[np.float64]:
    """Corners of the black square as intersections of lines fitted to its four sides.

    Along each side, ``n_t`` intensity profiles across the edge (bilinear samples every 0.5 px,
    about +-0.7 module) locate the edge where the profile crosses the mid level between ink and
    paper; a line is fitted per side and adjacent lines intersect in the corners. On blurred,
    noisy renders this is ~10x more accurate than ``cornerSubPix`` (which is biased toward the
    inside of an L corner) and cheaper than the AprilTag refinement; see docs/frontend.md.
    ``method="area"`` takes the edge as the integral of the normalised profile instead: exact for
    sharp, area-sampled edges at any sub-pixel phase (the crossing is biased by up to ~0.1 px
    toward pixel centres there), but worse once blur reaches ~1 px (the window sees the tails).
    Returns the input corners when a side lacks contrast or the result moves too far.
    """
    c0 = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    c = c0
    t = _linspace(n_t)
    rows = _rows(4 * n_t)
    for _ in range(iters):
        # the square's sides in plain floats: side k runs from corner k to corner k + 1
        cl = c.tolist()
        mx = (((cl[0][0] + cl[1][0]) + cl[2][0]) + cl[3][0]) / 4
        my = (((cl[0][1] + cl[1][1]) + cl[2][1]) + cl[3][1]) / 4
        dl, nl, lns = [], [], []
        for k in range(4):
            (ax, ay), (bx, by) = cl[k], cl[(k + 1) % 4]
            dx, dy = bx - ax, by - ay
            ln = math.hypot(dx, dy)
            if ln < 4:
                return c0
            ux, uy = dx / ln, dy / ln
            nx, ny = uy, -ux
            if nx * (0.5 * (ax + bx) - mx) + ny * (0.5 * (ay + by) - my) < 0:  # outward
                nx, ny = -nx, -ny
            dl.append((dx, dy))
            nl.append((nx, ny))
            lns.append(ln)
        d, nrm = np.array(dl), np.array(nl)
        w = max(1.5, min(4.0, 0.7 * ((((lns[0] + lns[1]) + lns[2]) + lns[3]) / 4) / n_modules))
        s = np.arange(-w, w + 1e-9, 0.5)
        ns = len(s)
        base = c[:, None, :] + t[None, :, None] * d[:, None, :]  # (4, T, 2)
        pts = (base[:, :, None, :] + s[None, None, :, None] * nrm[:, None, None, :]).reshape(4 * n_t, ns, 2)
        prof = cv2.remap(gray, pts.astype(np.float32), None, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
        lo, hi = prof[:, :3].sum(axis=1) / 3, prof[:, -3:].sum(axis=1) / 3  # ink inside, paper outside
        mid = 0.5 * (lo + hi)
        idx = (prof >= mid[:, None]).argmax(axis=1)  # first sample at or above the mid level
        i0 = np.maximum(idx - 1, 0)
        v0, v1 = prof[rows, i0], prof[rows, idx]
        dv = v1 - v0
        pos = dv > 0
        frac = np.where(pos, (mid - v0) / np.where(pos, dv, 1.0), 0.5)
        wgt = (((hi - lo) > 25) & (idx > 0)).reshape(4, n_t).astype(np.float64)
        n_ok = wgt.sum(axis=1)
        if n_ok.min() < 4:
            return c0
        if method == "area":
            # the bright share of the profile, integrated: exact for area-sampled edges of any
            # sub-pixel phase and any blur (the mid-level crossing is biased up to ~0.1 px toward
            # pixel centres on sharp edges: "pixel locking")
            f = np.clip((prof - lo[:, None]) / np.maximum(hi - lo, 1.0)[:, None], 0.0, 1.0)
            bright = 0.5 * (f[:, 1:] + f[:, :-1]).sum(axis=1) * 0.5  # trapezoid, 0.5 px steps
            off = s[-1] - bright
        else:
            off = s[i0] + 0.5 * frac
        e = base + off.reshape(4, n_t)[..., None] * nrm[:, None, :]  # edge points
        m = (e * wgt[..., None]).sum(axis=1) / n_ok[:, None]
        q = (e - m[:, None, :]) * np.sqrt(wgt)[..., None]
        qx, qy = q[..., 0], q[..., 1]
        ang = 0.5 * np.arctan2(2 * (qx * qy).sum(1), (qx ** 2).sum(1) - (qy ** 2).sum(1))
        # adjacent sides' lines meet in the corners (plain floats: four 2x2 systems)
        cs, sn, ml = np.cos(ang).tolist(), np.sin(ang).tolist(), m.tolist()
        new = []
        c0l = c0.tolist()
        for k in range(4):  # corner k: side k - 1 meets side k
            j = (k + 3) % 4
            dax, day, dbx, dby = cs[j], sn[j], cs[k], sn[k]
            det = day * dbx - dax * dby
            if abs(det) < 1e-6:
                return c0
            rx, ry = ml[k][0] - ml[j][0], ml[k][1] - ml[j][1]
            a = (ry * dbx - rx * dby) / det
            px, py = ml[j][0] + a * dax, ml[j][1] + a * day
            if abs(px - c0l[k][0]) > max_shift_px or abs(py - c0l[k][1]) > max_shift_px:
                return c0
            new.append((px, py))
        c = np.array(new)
    return c


def _finite(a: npt.NDArray[np.float64]) -> bool:
    """All of a small array's numbers finite (its sum is: NaN and inf propagate), without numpy's reductions."""
    return math.isfinite(sum(a.ravel().tolist()))


def _trace_ab(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]) -> float:
    """trace(a.T @ b) of two 3x3 matrices, i.e. the sum of their elementwise products."""
    return float(np.vdot(a, b))


def _rms_px(proj: npt.NDArray[np.float64], img: npt.NDArray[np.float64]) -> float:
    """Root mean square distance (px) between projected and detected corners, (n, 1, 2) each."""
    p, q = proj.reshape(-1).tolist(), img.reshape(-1).tolist()
    sq = [(p[i] - q[i]) ** 2 + (p[i + 1] - q[i + 1]) ** 2 for i in range(0, len(p), 2)]
    return math.sqrt(sum(sq) / len(sq))




@functools.lru_cache(maxsize=8)
def _linspace(n: int) -> npt.NDArray[np.float64]:
    t = np.linspace(0.2, 0.8, n)
    t.flags.writeable = False
    return t


@functools.lru_cache(maxsize=8)
def _rows(n: int) -> npt.NDArray[np.intp]:
    r = np.arange(n)
    r.flags.writeable = False
    return r


_EDGE_PAD = 8  # grey pixels around the corners' box that the edge refinement reads (profiles reach ~5)


class _GraySource:
    """Grey pixels for the marker stage: a whole grey array, or a Prepared frame converting on demand."""

    def __init__(self, src: Any) -> None:
        if isinstance(src, np.ndarray):
            self._arr: npt.NDArray[np.uint8] | None = src
            self._prep = None
            self.shape = (int(src.shape[0]), int(src.shape[1]))
        else:
            self._arr = None
            self._prep = src
            self.shape = (int(src.full.shape[0]), int(src.full.shape[1]))

    _last: tuple[int, int, int, int, npt.NDArray[np.uint8]] | None = None  # the last region converted

    def region(self, x0: int, y0: int, x1: int, y1: int) -> npt.NDArray[np.uint8]:
        if self._arr is not None:
            return self._arr[y0:y1, x0:x1]
        last = self._last
        if last is not None and last[0] <= x0 and last[1] <= y0 and x1 <= last[2] and y1 <= last[3]:
            # inside the region converted last (the corners' edge box inside the box they were found in)
            return last[4][y0 - last[1]:y1 - last[1], x0 - last[0]:x1 - last[0]]
        g = self._prep.gray_region(x0, y0, x1, y1)
        self._last = (x0, y0, x1, y1, g)
        return g

    def whole(self) -> npt.NDArray[np.uint8]:
        return self._arr if self._arr is not None else self._prep.gray


class MarkerDetector:
    """Replaceable marker stage: ``detect(gray, prev) -> MarkerPose | None``."""

    def __init__(self, hand: HandProfile, camera: CameraProfile, settings: MarkerSettings | None = None) -> None:
        self.settings = settings or MarkerSettings()
        a = hand.markers.aruco
        self.marker_id = a.id
        self.center_mm = np.asarray(a.center_mm, dtype=np.float64)
        s = a.side_mm / 2.0
        self.object_points = np.array([[-s, s, 0.0], [s, s, 0.0], [s, -s, 0.0], [-s, -s, 0.0]])
        dictionary = aruco_dictionary(a.dictionary)
        self.n_modules = int(dictionary.markerSize) + 2  # cells across the black square
        refine = _REFINE.get(self.settings.corner_refine, cv2.aruco.CORNER_REFINE_NONE)
        # fast pass: one adaptive-threshold window (~5x cheaper than OpenCV's default 3..23 sweep);
        # slow pass: the default sweep, when the fast one misses
        fast, slow = cv2.aruco.DetectorParameters(), cv2.aruco.DetectorParameters()
        w = self.settings.thresh_window_px | 1
        fast.adaptiveThreshWinSizeMin = fast.adaptiveThreshWinSizeMax = max(3, w)
        for p in (fast, slow):
            p.cornerRefinementMethod = refine
            p.minMarkerPerimeterRate = 0.02
        self._detectors = (cv2.aruco.ArucoDetector(dictionary, fast), cv2.aruco.ArucoDetector(dictionary, slow))
        self.camera = camera
        self.dist = np.asarray(camera.distortion, dtype=np.float64)
        self._k_cache: tuple[int, npt.NDArray[np.float64]] | None = None
        self.last_search = ""  # "lead", "roi", "full", "full-slow" or "none", for timings and tests
        self._found: npt.NDArray[np.float64] | None = None  # what the last call found
        self._before: npt.NDArray[np.float64] | None = None  # the corners the last call started from

    def _k(self, width: int) -> npt.NDArray[np.float64]:
        if self._k_cache is None or self._k_cache[0] != width:
            self._k_cache = (width, camera_matrix(self.camera, width))
        return self._k_cache[1]

    # ------------------------------------------------------------ detection

    def _find(self, detector: cv2.aruco.ArucoDetector, img: npt.NDArray[np.uint8]) -> npt.NDArray[np.float64] | None:
        corners, ids, _ = detector.detectMarkers(img)
        if ids is None:
            return None
        for c, i in zip(corners, ids.ravel(), strict=True):
            if int(i) == self.marker_id:
                return c.reshape(4, 2).astype(np.float64)
        return None

    def find_corners(self, gray: npt.NDArray[np.uint8] | Any,
                     prev: MarkerPose | None) -> npt.NDArray[np.float64] | None:
        """(4, 2) full-resolution corners in OpenCV order, or None.

        ``gray``: the full-resolution grey frame, or a :class:`~glovedrv.features.denoise.Prepared`
        (then only the rectangles searched are converted to grey). Search order: the fast
        detector in an ROI around the previous corners, then on the full frame, then the slow
        detector on the full frame.
        """
        src = _GraySource(gray)
        # the corners before ``prev``, when ``prev`` is what the last call found: the marker's last step
        before = self._before if prev is not None and self._found is not None and \
            prev.corners_px is self._found else None
        c = self._search(src, prev, before)
        if c is not None and self.settings.corner_refine == "edges":
            c = self._refine(src, c)
        self._before = prev.corners_px if prev is not None else None
        self._found = c
        return c

    def _refine(self, src: _GraySource, c: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Edge refinement of corners ``c``, reading grey only around their box."""
        h, w = src.shape
        lo, hi = c.min(axis=0), c.max(axis=0)
        x0, y0 = max(0, int(lo[0]) - _EDGE_PAD), max(0, int(lo[1]) - _EDGE_PAD)
        x1, y1 = min(w, int(hi[0]) + _EDGE_PAD + 1), min(h, int(hi[1]) + _EDGE_PAD + 1)
        off = np.array([x0, y0], dtype=np.float64)
        return refine_corners_edges(src.region(x0, y0, x1, y1), c - off, self.n_modules,
                                    method=self.settings.edge_method) + off

    def _search(self, gray: _GraySource | Any, prev: MarkerPose | None,
                before: npt.NDArray[np.float64] | None = None) -> npt.NDArray[np.float64] | None:
        if not isinstance(gray, _GraySource):
            gray = _GraySource(gray)
        h, w = gray.shape
        st = self.settings
        fast, slow = self._detectors
        if prev is not None:
            (ax, ay), (bx, by), (cx, cy), (dx, dy) = prev.corners_px.tolist()
            lx, hx = min(ax, bx, cx, dx), max(ax, bx, cx, dx)
            ly, hy = min(ay, by, cy, dy), max(ay, by, cy, dy)
            rois = []
            if before is not None and st.lead_margin > 0:
                # first a tight ROI where the marker goes on at its last step's speed
                sx, sy = (prev.corners_px - before).mean(axis=0).tolist()
                mx = max((hx - lx) * st.lead_margin, st.lead_min_px) + abs(sx)
                my = max((hy - ly) * st.lead_margin, st.lead_min_px) + abs(sy)
                rois.append((lx + sx - mx, ly + sy - my, hx + sx + mx, hy + sy + my))
            mx, my = max((hx - lx) * st.roi_margin, st.roi_min_px), max((hy - ly) * st.roi_margin, st.roi_min_px)
            rois.append((lx - mx, ly - my, hx + mx, hy + my))
            for name, (rx0, ry0, rx1, ry1) in zip(("lead", "roi")[-len(rois):], rois, strict=True):
                x0, y0 = int(max(0, rx0)), int(max(0, ry0))
                x1, y1 = int(min(w, rx1)), int(min(h, ry1))
                if x1 - x0 > 16 and y1 - y0 > 16:
                    c = self._find(fast, gray.region(x0, y0, x1, y1))
                    if c is not None:
                        self.last_search = name
                        return c + [x0, y0]
        whole = gray.whole()
        for name, det in (("full", fast), ("full-slow", slow)):
            c = self._find(det, whole)
            if c is not None:
                self.last_search = name
                return c
        self.last_search = "none"
        return None

    # ------------------------------------------------------------ pose

    def pose(self, corners: npt.NDArray[np.float64], width: int, prev: MarkerPose | None) -> MarkerPose | None:
        """Hand frame from the four corners: both IPPE_SQUARE solutions, each refined by
        Levenberg-Marquardt on the reprojection error (near-frontal views, where IPPE's two
        solutions straddle the truth, come out about twice as accurate), then the better one --
        or, when both reproject about equally, the one continuing ``prev``."""
        k = self._k(width)
        img = np.ascontiguousarray(corners, dtype=np.float64).reshape(4, 1, 2)
        ok, rvecs, tvecs, errs = cv2.solvePnPGeneric(self.object_points, img, k, self.dist,
                                                     flags=cv2.SOLVEPNP_IPPE_SQUARE)
        ippe_err = np.asarray(errs, dtype=np.float64).ravel() if errs is not None else None  # sorted, best first
        if not ok or not rvecs or not all(_finite(r) for r in rvecs):
            # IPPE_SQUARE is NaN on an exactly fronto-parallel, centred square (synthetic frames): SQPnP
            try:
                ok, rv, tv = cv2.solvePnP(self.object_points, img, k, self.dist, flags=cv2.SOLVEPNP_SQPNP)
            except cv2.error:  # degenerate corners (collapsed quad)
                return None
            if not ok or not _finite(rv):
                return None
            rvecs, tvecs, ippe_err = (rv,), (tv,), None
        ratio = self.settings.ambiguity_ratio
        n = len(rvecs)
        sols = [(rv, tv.reshape(3, 1), float(ippe_err[j]) if ippe_err is not None else float("nan"),
                 cv2.Rodrigues(rv)[0]) for j, (rv, tv) in enumerate(zip(rvecs, tvecs, strict=True))]
        ambiguous = n == 2 and ippe_err is not None and ippe_err[1] <= max(ippe_err[0] * ratio, 0.05)
        if ambiguous and prev is not None:
            # the two poses reproject almost equally (a near-frontal view): refine the one continuing
            # the last pose first, and the other only when the refined first could be clearly worse
            order = sorted(range(2), key=lambda j: -_trace_ab(prev.rotation, sols[j][3]))
            first = self._refined(sols[order[0]], img, k)
            if first[0] <= max(sols[order[1]][2] * ratio, 0.05):
                best = first
            else:
                cands = sorted([first, self._refined(sols[order[1]], img, k)], key=lambda c: c[0])
                best = cands[0]
                if cands[1][0] <= max(best[0] * ratio, 0.05):
                    best = max(cands, key=lambda c: _trace_ab(prev.rotation, c[1]))
        elif ambiguous:  # first frame: no pose to continue, the better refined one
            best = min((self._refined(sol, img, k) for sol in sols), key=lambda c: c[0])
        else:  # one clear solution (the second, if any, reprojects clearly worse: no refinement)
            best = self._refined(sols[0], img, k)
        err, r, t_marker = best
        if not (np.isfinite(err) and t_marker[2] > 0):
            return None
        position = t_marker - r @ self.center_mm
        return MarkerPose(rotation=r, position_mm=position, corners_px=np.asarray(corners, dtype=np.float64),
                          reprojection_error_px=err)

    def _refined(self, sol: tuple[Any, Any, float, npt.NDArray[np.float64]], img: npt.NDArray[np.float64],
                 k: npt.NDArray[np.float64]) -> tuple[float, npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """(reprojection error px, rotation, marker translation) of one PnP solution after LM refinement."""
        rv, tv, _, rot = sol
        if self.settings.refine_lm:
            rv2, tv2 = cv2.solvePnPRefineLM(self.object_points, img, k, self.dist, rv.copy(), tv.copy(), _LM)
            if _finite(rv2) and _finite(tv2):  # LM can fail on exactly frontal views
                rv, tv = rv2, tv2
                rot = cv2.Rodrigues(rv)[0]
        proj, _ = cv2.projectPoints(self.object_points, rv, tv, k, self.dist)
        return _rms_px(proj, img), rot, tv.reshape(3)

    def detect(self, gray: npt.NDArray[np.uint8] | Any, prev: MarkerPose | None = None) -> MarkerPose | None:
        """``gray``: the full-resolution grey frame, or a Prepared frame (see :meth:`find_corners`)."""
        corners = self.find_corners(gray, prev)
        if corners is None:
            return None
        return self.pose(corners, _GraySource(gray).shape[1], prev)
