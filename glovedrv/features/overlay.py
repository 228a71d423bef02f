"""Debug overlay: what the front end saw, drawn over the frame for people to look at.

``draw_overlay(image, features, camera) -> image`` (a new BGR image, the input is untouched):
the marker outline and hand axes (x red, y green, z blue), each visible tip (a ring in its
marker colour and the finger's initial), the silhouette's convex hull (yellow), the marker's
x- and y-axis lines through its centre and the h1/h2, w1/w2 distances of docs/method.md §9
(magenta / cyan), and the figures in a corner. ``glovedrv estimate --overlay DIR`` writes these.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.features.aruco import camera_matrix
from glovedrv.features.silhouette import hull_geometry
from glovedrv.joints import FINGERS
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.types import BGRBuffer, Features

TIP_BGR = {"thumb": (255, 0, 255), "index": (0, 200, 0), "middle": (255, 60, 0), "ring": (255, 255, 0),
           "little": (0, 230, 255)}
AXIS_MM = 30.0


def _pt(p: npt.ArrayLike) -> tuple[int, int]:
    q = np.asarray(p, dtype=float)
    return int(round(q[0] * 16)), int(round(q[1] * 16))


def _line(img: BGRBuffer, a: npt.ArrayLike, b: npt.ArrayLike, col: tuple[int, int, int], th: int = 1) -> None:
    cv2.line(img, _pt(a), _pt(b), col, th, cv2.LINE_AA, 4)


def draw_overlay(image: BGRBuffer, features: Features, camera: CameraProfile,
                 hand: HandProfile | None = None) -> BGRBuffer:
    """The frame with the detected marker, tips, hull and h/w construction drawn on it.

    ``hand`` (optional) supplies the marker centre and tip colours; without it the defaults are used.
    """
    out = image.copy()
    h_img, w_img = out.shape[:2]
    k = camera_matrix(camera, w_img)
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    center_mm = np.asarray(hand.markers.aruco.center_mm if hand is not None else [0.0, 0.0, 0.0], dtype=float)
    m = features.marker
    lines: list[str] = []
    if m is not None:
        cv2.polylines(out, [np.round(m.corners_px * 16).astype(np.int32).reshape(-1, 1, 2)], True, (0, 255, 255),
                      1, cv2.LINE_AA, 4)
        o = m.rotation @ center_mm + m.position_mm
        pts = np.array([o] + [o + m.rotation[:, i] * AXIS_MM for i in range(3)])
        if (pts[:, 2] > 1.0).all():
            px = np.stack([fx * pts[:, 0] / pts[:, 2] + cx, fy * pts[:, 1] / pts[:, 2] + cy], axis=1)
            for i, col in enumerate(((0, 0, 255), (0, 255, 0), (255, 0, 0))):
                _line(out, px[0], px[i + 1], col, 2)
        wr = m.wrist()
        (px_, py_, pz_), (r_, p_, y_) = wr.position_mm, wr.rotation_deg
        lines.append(f"pos {px_:.0f} {py_:.0f} {pz_:.0f} mm  rpy {r_:.1f} {p_:.1f} {y_:.1f}")
    else:
        lines.append("no marker")
    for i, f in enumerate(FINGERS):
        if not features.tip_visible[i]:
            continue
        col = tuple(int(v) for v in getattr(hand.markers.tips, f).color_bgr) if hand is not None else TIP_BGR[f]
        c = features.tips_px[i]
        cv2.circle(out, _pt(c), 9 * 16, (255, 255, 255), 2, cv2.LINE_AA, 4)
        cv2.circle(out, _pt(c), 7 * 16, col, 2, cv2.LINE_AA, 4)
        cv2.putText(out, f[0].upper(), (int(c[0]) + 10, int(c[1]) - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (255, 255, 255), 1, cv2.LINE_AA)
    mask = features.mask
    if m is not None and mask is not None and mask.size:
        s = w_img / mask.shape[1]  # mask pixel -> image pixel
        off = (s - 1) / 2.0
        _, g = hull_geometry(mask, m.rotation, m.position_mm, center_mm, fx / s, fy / s, (cx - off) / s,
                             (cy - off) / s)
        if g is not None:
            def up(p: npt.ArrayLike) -> npt.NDArray[np.float64]:
                return np.asarray(p, dtype=float) * s + off

            hull = up(g.hull_px)
            cv2.polylines(out, [np.round(hull * 16).astype(np.int32).reshape(-1, 1, 2)], True, (0, 255, 255), 1,
                          cv2.LINE_AA, 4)
            c = up(g.center_px)
            span = float(max(w_img, h_img))
            for d, pts, col in ((g.x_dir, g.h_points_px, (255, 0, 255)), (g.y_dir, g.w_points_px, (255, 255, 0))):
                _line(out, c - d * span, c + d * span, col, 1)
                for p in up(pts):
                    foot = c + d * float(np.dot(p - c, d))  # perpendicular foot on the axis line
                    _line(out, foot, p, col, 2)
                    cv2.circle(out, _pt(p), 3 * 16, col, -1, cv2.LINE_AA, 4)
    sil = features.silhouette
    if sil is not None:
        lines.append(f"A {sil.area_mm2:.0f} mm2 ({sil.area_norm:.3g})  P {sil.perimeter_mm:.0f} mm "
                     f"({sil.perimeter_norm:.3g})  aspect {sil.aspect:.3f}")
    if features.timings_ms:
        lines.append("  ".join(f"{k} {v:.2f}" for k, v in features.timings_ms.items()) + " ms")
    if lines:
        band = out[: 8 + 15 * len(lines)]
        band[:] = (band * 0.45).astype(np.uint8)  # darken behind the text
    for j, text in enumerate(lines):
        cv2.putText(out, text, (6, 15 + 15 * j), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return out
