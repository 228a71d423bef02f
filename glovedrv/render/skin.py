"""Shaded skin primitives of the full renderer: finger capsules, prepared in one vectorised pass.

Each capsule is drawn as a darker anti-aliased outline shape (side quad + end
discs: the silhouette), then a lit core and a highlight offset toward the light
(a cheap cylinder shading), darker with depth so overlapping fingers separate.
The label image gets the same outline shape without anti-aliasing.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.render.scene import MIN_Z_MM, ONE, SHIFT, ProjectedScene
from glovedrv.render.silhouette import SilhouettePrims

F64 = npt.NDArray[np.float64]
LIGHT_2D = np.array([-0.45, -0.89])  # image-plane direction toward the light (upper left)


def light_direction(light_deg: float | None) -> F64:
    """Unit image-plane direction toward the light: ``light_deg`` counter-clockwise from +x as seen
    (image y points down), ``None`` the default :data:`LIGHT_2D`."""
    if light_deg is None:
        return LIGHT_2D
    a = np.radians(float(light_deg))
    return np.array([np.cos(a), -np.sin(a)])
OUTER_GAIN = 0.8
BANDS = ((1.35, 0.12, 0.93), (0.5, 0.34, 1.03))  # (width / radius, offset / radius, colour gain)
DEPTH_FALLOFF_PER_MM = 0.0045


def depth_shade(z_mm: npt.ArrayLike, z_ref_mm: float) -> F64:
    """Brightness factor: 1 at the hand origin's depth, darker farther away (0.5 .. 1.1)."""
    return np.clip(1.0 - DEPTH_FALLOFF_PER_MM * (np.asarray(z_mm, dtype=float) - z_ref_mm), 0.5, 1.1)


def capsule_draws(scene: ProjectedScene, prims: SilhouettePrims, skin_bgr: F64,
                  marker_discs: bool, light_2d: F64 = LIGHT_2D) -> list[tuple[Any, ...] | None]:
    """Per capsule (finger * 3 + segment) everything cv2 needs, as Python values (None = not drawable);
    ``light_2d`` the unit image direction toward the light (:func:`light_direction`)."""
    jp = scene.draw_px[0]  # (5, 4, 2)
    jc = scene.draw_cam_mm[0]
    p0, p1 = jp[:, :3].reshape(15, 2), jp[:, 1:].reshape(15, 2)
    r0, r1 = scene.seg_r0_px[0].reshape(15), scene.seg_r1_px[0].reshape(15)
    zmid = 0.5 * (jc[:, :3, 2] + jc[:, 1:, 2]).reshape(15)
    shade = depth_shade(zmid, float(scene.pos_mm[0, 2]))
    d = p1 - p0
    ln = np.hypot(d[:, 0], d[:, 1])
    safe = np.where(ln > 1e-6, ln, 1.0)
    nrm = np.where((ln > 1e-6)[:, None], np.stack([-d[:, 1], d[:, 0]], axis=1) / safe[:, None], 0.0)
    side = nrm @ light_2d
    rmean = 0.5 * (r0 + r1)
    fx = lambda a: np.rint(np.clip(a, -1e6, 1e6) * ONE).astype(np.int64).tolist()  # noqa: E731
    c0, c1 = fx(p0), fx(p1)
    f0 = np.maximum(np.rint(r0 * ONE), 1).astype(np.int64).tolist()
    f1 = np.maximum(np.rint(r1 * ONE), 1).astype(np.int64).tolist()
    outer = np.clip(skin_bgr[None] * (OUTER_GAIN * shade)[:, None], 0, 255).tolist()
    bands = []
    for width, off, gain in BANDS:
        o = nrm * (side * off * rmean)[:, None]
        th = np.rint(width * rmean).astype(np.int64).tolist()
        col = np.clip(skin_bgr[None] * (gain * shade)[:, None], 0, 255).tolist()
        bands.append((fx(p0 + o), fx(p1 + o), th, col))
    tip_disc = np.maximum(np.rint(scene.marker_r_px[0] * ONE), 1).astype(np.int64).tolist()
    tip_c = fx(scene.joints_px[0, :, 3])
    tip_ok = (scene.joints_cam_mm[0, :, 3, 2] > MIN_Z_MM).tolist()
    ok = prims.quad_ok[0].tolist()
    out: list[tuple[Any, ...] | None] = []
    for k in range(15):
        if not ok[k]:
            out.append(None)
            continue
        f, s = divmod(k, 3)
        disc = (tuple(tip_c[f]), tip_disc[f]) if (s == 2 and marker_discs and tip_ok[f]) else None
        out.append((prims.quads[0, k], tuple(c0[k]), tuple(c1[k]), f0[k], f1[k], tuple(outer[k]),
                    [(tuple(b[0][k]), tuple(b[1][k]), b[2][k], tuple(b[3][k])) for b in bands], disc))
    return out


def draw_capsule(img: npt.NDArray[np.uint8], lab: npt.NDArray[np.uint8], item: tuple[Any, ...], label: int) -> None:
    quad, c0, c1, f0, f1, outer, bands, disc = item
    cv2.fillConvexPoly(img, quad, outer, cv2.LINE_AA, SHIFT)
    cv2.circle(img, c0, f0, outer, -1, cv2.LINE_AA, SHIFT)
    cv2.circle(img, c1, f1, outer, -1, cv2.LINE_AA, SHIFT)
    cv2.fillConvexPoly(lab, quad, label, cv2.LINE_8, SHIFT)
    cv2.circle(lab, c0, f0, label, -1, cv2.LINE_8, SHIFT)
    cv2.circle(lab, c1, f1, label, -1, cv2.LINE_8, SHIFT)
    for a, b, th, col in bands:
        if th >= 1:
            cv2.line(img, a, b, col, th, cv2.LINE_AA, SHIFT)
    if disc is not None:  # the tip marker's disc belongs to the silhouette; its visible part is painted later
        cv2.circle(img, disc[0], disc[1], outer, -1, cv2.LINE_AA, SHIFT)
        cv2.circle(lab, disc[0], disc[1], label, -1, cv2.LINE_8, SHIFT)
