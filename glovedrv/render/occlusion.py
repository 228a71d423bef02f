"""Per-pixel depth test for the fingertip markers (the one place where being exact matters).

Painter's order is good enough for skin against skin, but whether a tip marker
is visible is ground truth the estimator is scored on. So each marker's disc is
ray-cast: for every pixel of its small bounding box, the ray from the camera
centre is intersected with the marker sphere (radius ``markers.tips.radius_mm``
around the tip point), with every other finger capsule (the marker's own distal
phalanx excepted: the marker sits on it) and with the palm's camera-facing
face; the marker pixel is visible where the sphere is the nearest hit.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.render.scene import MIN_Z_MM, SHIFT, HandModel, Lens, ProjectedScene
from glovedrv.render.silhouette import SilhouettePrims, draw_palm_faces

F64 = npt.NDArray[np.float64]
# camera-frame direction toward the light: up-left and from the camera side
LIGHT_CAM = np.array([-0.38, -0.62, -0.69]) / np.linalg.norm([-0.38, -0.62, -0.69])


@dataclass(frozen=True)
class MarkerHit:
    """One marker's pixels in the box ``[x0, x0 + w) x [y0, y0 + h)`` (may extend past the image)."""

    x0: int
    y0: int
    cover: npt.NDArray[np.float32]  # (h, w) disc coverage 0..1 (anti-aliased edge)
    visible: npt.NDArray[np.bool_]  # (h, w) marker pixel and nearest surface
    total: int  # marker pixels if nothing occluded it (cover >= 0.5), in frame or not
    normals: F64  # (h, w, 3) sphere normals (camera frame) for shading


def _capsule_t(d: F64, pa: F64, pb: F64, ra: F64) -> F64:
    """Ray (origin 0, unit directions ``d`` (P, 3)) vs capsules (K,) -> distance (K, P), inf = miss."""
    ba = pb - pa  # (K, 3)
    oa = -pa
    baba = np.einsum("ki,ki->k", ba, ba)[:, None]
    bard = d @ ba.T  # (P, K)
    bard = bard.T  # (K, P)
    baoa = np.einsum("ki,ki->k", ba, oa)[:, None]
    rdoa = (d @ oa.T).T
    oaoa = np.einsum("ki,ki->k", oa, oa)[:, None]
    r2 = (ra * ra)[:, None]
    a = baba - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - r2 * baba
    h = b * b - a * c
    out = np.full(a.shape, np.inf)
    hit = h >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-b - np.sqrt(np.where(hit, h, 0.0))) / a
    y = baoa + t * bard
    body = hit & (y > 0) & (y < baba) & (a > 1e-12)
    out[body] = t[body]
    # caps: the sphere at the nearer end of the axis
    cap = hit & ~body
    use_a = y <= 0
    cen = np.where(use_a[..., None], pa[:, None, :], pb[:, None, :])  # (K, P, 3)
    bb = -np.einsum("pi,kpi->kp", d, cen)  # dot(d, oc) with oc = -cen
    cc = np.einsum("kpi,kpi->kp", cen, cen) - r2
    hh = bb * bb - cc
    ok = cap & (hh > 0)
    tc = -bb - np.sqrt(np.where(ok, hh, 0.0))
    out[ok] = tc[ok]
    out[out < 0] = np.inf
    return out


def marker_hits(model: HandModel, scene: ProjectedScene, prims: SilhouettePrims, lens: Lens,
                back_view: bool) -> list[MarkerHit | None]:
    """Ray-cast the five tip markers of pose 0 of ``scene`` at once (None: behind the camera)."""
    jp, jc = scene.draw_px[0], scene.draw_cam_mm[0]  # capsules as drawn
    cpx = scene.joints_px[0, :, 3]  # markers: centred at the tip points
    rpx = scene.marker_r_px[0]
    rm = model.marker_radius_mm
    ok = scene.joints_cam_mm[0, :, 3, 2] > MIN_Z_MM + rm
    if not ok.any():
        return [None] * 5
    fs = np.nonzero(ok)[0]
    x0 = np.floor(cpx[fs, 0] - rpx[fs]).astype(int) - 1
    y0 = np.floor(cpx[fs, 1] - rpx[fs]).astype(int) - 1
    side = int(np.ceil(2 * rpx[fs].max())) + 4  # one square box size for all markers
    g = np.arange(side, dtype=float)
    uu = x0[:, None, None] + g[None, None, :]  # (M, 1, S)
    vv = y0[:, None, None] + g[None, :, None]  # (M, S, 1)
    uu, vv = np.broadcast_arrays(uu, vv)
    dist = np.hypot(uu - cpx[fs, 0, None, None], vv - cpx[fs, 1, None, None])
    cover = np.clip(rpx[fs, None, None] + 0.5 - dist, 0.0, 1.0).astype(np.float32)  # (M, S, S)
    d = np.stack([(uu - lens.cx) / lens.fx, (vv - lens.cy) / lens.fy, np.ones_like(uu)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    d = d.reshape(len(fs), -1, 3)  # (M, P, 3)
    c = scene.joints_cam_mm[0, fs, 3]  # (M, 3)
    b = np.einsum("mpi,mi->mp", d, c)
    disc = b * b - (np.einsum("mi,mi->m", c, c) - rm * rm)[:, None]
    t_m = b - np.sqrt(np.maximum(disc, 0.0))
    # occluders: capsules whose image box meets any marker box; a marker's own distal phalanx excluded
    r_end = np.maximum(scene.seg_r0_px[0], scene.seg_r1_px[0])  # (5, 3)
    lo = (np.minimum(jp[:, :3], jp[:, 1:]) - r_end[..., None]).reshape(15, 2)
    hi = (np.maximum(jp[:, :3], jp[:, 1:]) + r_end[..., None]).reshape(15, 2)
    near = ((lo[:, None, 0] < x0[None] + side) & (hi[:, None, 0] > x0[None])
            & (lo[:, None, 1] < y0[None] + side) & (hi[:, None, 1] > y0[None]))  # (15, M)
    near[fs * 3 + 2, np.arange(len(fs))] = False
    zok = ((jc[:, :3, 2] > MIN_Z_MM) & (jc[:, 1:, 2] > MIN_Z_MM)).reshape(15)
    near &= zok[:, None]
    # a capsule entirely farther than a marker's centre cannot hide any of its front surface
    zmin = (np.minimum(jc[:, :3, 2], jc[:, 1:, 2]) - model.seg_radii_mm).reshape(15)
    near &= zmin[:, None] < c[None, :, 2]
    t_occ = _palm_t(model, scene, prims, d, x0, y0, side, back_view)
    covered = cover.reshape(len(fs), -1) >= 0.5  # (M, P): only these rays matter
    ks = np.nonzero(near.any(axis=1))[0]
    if len(ks):
        mi, pi = np.nonzero(covered)
        fi, si = np.divmod(ks, 3)
        t_caps = _capsule_t(d[mi, pi], jc[fi, si], jc[fi, si + 1], model.seg_radii_mm[fi, si])  # (K, Q)
        t_caps[~near[ks][:, mi]] = np.inf
        t_occ[mi, pi] = np.minimum(t_occ[mi, pi], t_caps.min(axis=0))
    visible = covered & (t_m < t_occ)
    normals = (d * t_m[..., None] - c[:, None, :]) / rm
    out: list[MarkerHit | None] = [None] * 5
    for j, f in enumerate(fs.tolist()):
        out[f] = MarkerHit(int(x0[j]), int(y0[j]), cover[j], visible[j].reshape(side, side),
                           int(np.count_nonzero(cover[j] >= 0.5)), normals[j].reshape(side, side, 3))
    return out


def _palm_t(model: HandModel, scene: ProjectedScene, prims: SilhouettePrims, d: F64, x0: npt.NDArray[np.int_],
            y0: npt.NDArray[np.int_], side: int, back_view: bool) -> F64:
    """(M, P) distance along each ray to the palm's camera-facing face, where the ray meets the palm silhouette."""
    m_count = d.shape[0]
    out = np.full(d.shape[:2], np.inf)
    hull, faces = prims.palm[0], prims.palm_faces[0]
    if hull is None and faces is None:
        return out
    inside = np.zeros((m_count, side, side), np.uint8)
    for j in range(m_count):
        off = np.array([int(x0[j]) << SHIFT, int(y0[j]) << SHIFT], dtype=np.int32)
        if hull is not None:
            cv2.fillConvexPoly(inside[j], hull - off, 1, cv2.LINE_8, SHIFT)
        else:
            draw_palm_faces(inside[j], (faces[0] - off, faces[1] - off, faces[2] - off), 1)  # type: ignore[index]
    m = inside.reshape(m_count, -1).astype(bool)
    if not m.any():
        return out
    rot, pos = scene.rot[0], scene.pos_mm[0]
    z_face = model.back_z_mm if back_view else model.back_z_mm - model.thickness_mm
    nrm = rot[:, 2]
    p0 = pos + nrm * z_face
    den = d[m] @ nrm
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(np.abs(den) > 1e-6, (p0 @ nrm) / den, np.nan)
    fallback = float(np.linalg.norm(p0))
    out[m] = np.where(np.isfinite(t) & (t > 0), t, fallback)
    return out


def shade_marker(img: npt.NDArray[np.uint8], lab: npt.NDArray[np.uint8], hit: MarkerHit,
                 color_bgr: F64, label: int) -> int:
    """Paint the visible part of a marker (shaded sphere, anti-aliased rim); returns visible in-frame pixels."""
    hh, ww = hit.visible.shape
    ih, iw = img.shape[:2]
    ax0, ay0 = max(hit.x0, 0), max(hit.y0, 0)
    ax1, ay1 = min(hit.x0 + ww, iw), min(hit.y0 + hh, ih)
    if ax1 <= ax0 or ay1 <= ay0:
        return 0
    sl = (slice(ay0 - hit.y0, ay1 - hit.y0), slice(ax0 - hit.x0, ax1 - hit.x0))
    vis = hit.visible[sl]
    n = hit.normals[sl]
    diffuse = np.clip(n @ LIGHT_CAM, 0.0, 1.0)
    refl = 2 * diffuse * n[..., 2] - LIGHT_CAM[2]  # reflected light toward the viewer (z)
    spec = np.clip(-refl, 0.0, 1.0) ** 24
    col = color_bgr[None, None, :] * (0.42 + 0.62 * diffuse)[..., None] + 200.0 * spec[..., None]
    a = (hit.cover[sl] * vis)[..., None]
    roi = img[ay0:ay1, ax0:ax1]
    roi[:] = np.clip(col * a + roi * (1.0 - a), 0, 255).astype(np.uint8)
    lab[ay0:ay1, ax0:ax1][vis] = label
    return int(np.count_nonzero(vis))


def count_in_frame(hit: MarkerHit, shape: tuple[int, ...]) -> int:
    """Visible marker pixels inside an image of ``shape`` (h, w, ...) without painting them."""
    hh, ww = hit.visible.shape
    ax0, ay0 = max(hit.x0, 0), max(hit.y0, 0)
    ax1, ay1 = min(hit.x0 + ww, shape[1]), min(hit.y0 + hh, shape[0])
    if ax1 <= ax0 or ay1 <= ay0:
        return 0
    return int(np.count_nonzero(hit.visible[ay0 - hit.y0:ay1 - hit.y0, ax0 - hit.x0:ax1 - hit.x0]))
