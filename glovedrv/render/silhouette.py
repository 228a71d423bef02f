"""Silhouette fast path: the hand's binary mask, no shading, texture or marker colours.

The mask is the union of the palm prism and the finger capsules (plus the tip
markers where they stick out of the finger), so drawing order does not matter:
each pose costs one convex fill for the palm, 15 quads and 20 discs, all with
sub-pixel (``shift``) coordinates. The full renderer's mask uses the very same
primitives, so both agree pixel for pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.render.scene import MIN_Z_MM, SHIFT, HandModel, ProjectedScene, capsule_quads, to_fixed

I32 = npt.NDArray[np.int32]


@dataclass(frozen=True)
class SilhouettePrims:
    """Fixed-point primitives of N hands, ready for cv2 (units 1/2^SHIFT px)."""

    palm: list[I32 | None]  # per pose: convex hull (K, 2) of both palm faces, or None (not drawable)
    palm_faces: list[tuple[I32, I32, I32] | None]  # non-convex outlines: back, front, side quads (M, 4, 2)
    quads: I32  # (N, 15, 4, 2)
    quad_ok: npt.NDArray[np.bool_]  # (N, 15)
    centres: I32  # (N, 25, 2): 20 capsule-chain discs, then the 5 tip markers
    radii: I32  # (N, 25)
    disc_ok: npt.NDArray[np.bool_]  # (N, 25)


def silhouette_prims(model: HandModel, scene: ProjectedScene, markers: bool) -> SilhouettePrims:
    n = scene.draw_px.shape[0]
    jp = scene.draw_px
    m = scene.palm_back_px.shape[1]
    quads_f = capsule_quads(jp[:, :, :3], jp[:, :, 1:], scene.seg_r0_px, scene.seg_r1_px).reshape(n, 120)
    # one fixed-point conversion for everything: quads, disc centres, disc radii, palm faces
    fixed = to_fixed(np.concatenate([quads_f, jp.reshape(n, 40), scene.joints_px[:, :, 3].reshape(n, 10),
                                     scene.joint_r_px.reshape(n, 20), scene.marker_r_px,
                                     scene.palm_back_px.reshape(n, 2 * m), scene.palm_front_px.reshape(n, 2 * m)],
                                    axis=1))
    quads = fixed[:, :120].reshape(n, 15, 4, 2)
    centres = fixed[:, 120:170].reshape(n, 25, 2)
    rad = np.maximum(fixed[:, 170:195], 1)
    bpx = fixed[:, 195:195 + 2 * m].reshape(n, m, 2)
    fpx = fixed[:, 195 + 2 * m:].reshape(n, m, 2)
    zok = scene.draw_cam_mm[..., 2] > MIN_Z_MM  # (N, 5, 4)
    quad_ok = (zok[:, :, :3] & zok[:, :, 1:]).reshape(n, 15)
    tip_ok = (scene.joints_cam_mm[:, :, 3, 2] > MIN_Z_MM) & markers
    disc_ok = np.concatenate([zok.reshape(n, 20), tip_ok], axis=1)
    palm: list[I32 | None] = []
    faces: list[tuple[I32, I32, I32] | None] = []
    pok = (scene.palm_back_z > MIN_Z_MM).all(axis=1) & (scene.palm_front_z > MIN_Z_MM).all(axis=1)
    for i in range(n):
        if not pok[i]:
            palm.append(None)
            faces.append(None)
        elif model.palm_convex:
            palm.append(cv2.convexHull(np.concatenate([bpx[i], fpx[i]])))
            faces.append(None)
        else:
            b, f = bpx[i], fpx[i]
            sides = np.stack([b, np.roll(b, -1, axis=0), np.roll(f, -1, axis=0), f], axis=1)
            palm.append(None)
            faces.append((b, f, np.ascontiguousarray(sides)))
    return SilhouettePrims(palm, faces, quads, quad_ok, centres, rad, disc_ok)


def draw_silhouette(mask: npt.NDArray[np.uint8], prims: SilhouettePrims, i: int, value: int = 255) -> None:
    """Draw pose ``i``'s silhouette into ``mask`` (uint8, any size matching the lens)."""
    hull = prims.palm[i]
    if hull is not None:
        cv2.fillConvexPoly(mask, hull, value, cv2.LINE_8, SHIFT)
    else:
        fc = prims.palm_faces[i]
        if fc is not None:
            draw_palm_faces(mask, fc, value)
    ok = prims.quad_ok[i]
    for k, q in enumerate(prims.quads[i]):
        if ok[k]:
            cv2.fillConvexPoly(mask, q, value, cv2.LINE_8, SHIFT)
    dok = prims.disc_ok[i].tolist()
    for (cx, cy), r, good in zip(prims.centres[i].tolist(), prims.radii[i].tolist(), dok, strict=True):
        if good:
            cv2.circle(mask, (cx, cy), r, value, -1, cv2.LINE_8, SHIFT)


def draw_palm_faces(img: npt.NDArray[np.uint8], faces: tuple[I32, I32, I32], value: int | tuple[int, ...]) -> None:
    """A non-convex palm prism: both faces and every side wall."""
    back, front, sides = faces
    cv2.fillPoly(img, [front], value, cv2.LINE_8, SHIFT)
    for q in sides:
        cv2.fillConvexPoly(img, q, value, cv2.LINE_8, SHIFT)
    cv2.fillPoly(img, [back], value, cv2.LINE_8, SHIFT)
