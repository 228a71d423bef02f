"""The hand outline read per finger: where it meets the image border (a finger cut by the frame, not
hidden by the hand), and how far it reaches past each finger's knuckle in the hand frame (the
evidence for a hidden finger's flexion, :mod:`glovedrv.temporal.outline`)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.profile.models import HandProfile
from glovedrv.types import MaskBuffer

BORDER_STEP_PX = 2  # every this many processing pixels along the border


def border_contact(mask: MaskBuffer, scale: float = 1.0, step: int = BORDER_STEP_PX) -> npt.NDArray[np.float64]:
    """(k, 2) full-resolution pixel positions (u, v) of hand-mask pixels on the image's outermost rows and
    columns, every ``step``-th along each side; ``scale`` = full / processing resolution. Empty (0, 2) when
    the hand is clear of the border."""
    h, w = mask.shape[:2]
    parts = []
    for line, fixed, horizontal in ((mask[0], 0, True), (mask[h - 1], h - 1, True),
                                    (mask[:, 0], 0, False), (mask[:, w - 1], w - 1, False)):
        idx = np.flatnonzero(line[::step]) * step
        if idx.size:
            other = np.full(idx.size, fixed, dtype=np.float64)
            parts.append(np.column_stack([idx, other] if horizontal else [other, idx]).astype(np.float64))
    if not parts:
        return np.empty((0, 2))
    pts = np.concatenate(parts)
    return (pts + 0.5) * scale - 0.5  # a processing pixel's centre in full-resolution pixels


# ---------------------------------------------------------------- per-finger reach in the hand frame

@dataclass(frozen=True)
class FingerSectors:
    """Where each long finger's outline is read, in the hand frame (the back-of-hand plane z = 0, mm).

    ``base_mm`` (5, 3): every finger's base joint (MP; thumb CM); ``x_lo_mm`` / ``x_hi_mm`` (5,): the
    strip across the hand (+x) that belongs to each long finger (half way to its neighbours; the outer
    fingers as wide on their free side); the thumb's row is NaN (not read).
    """

    base_mm: npt.NDArray[np.float64]
    x_lo_mm: npt.NDArray[np.float64]
    x_hi_mm: npt.NDArray[np.float64]

    @classmethod
    def from_profile(cls, hand: HandProfile) -> FingerSectors:
        from glovedrv.kinematics import HandGeometry
        from glovedrv.temporal.util import HandFk

        return cls.from_bases(HandFk(HandGeometry.from_profile(hand)).hand(np.zeros((5, 4)))[:, 0])

    @classmethod
    def from_bases(cls, base_mm: npt.ArrayLike) -> FingerSectors:
        b = np.asarray(base_mm, dtype=np.float64)
        order = np.argsort(b[1:, 0]) + 1  # long fingers across the hand (a left hand is mirrored)
        xs = b[order, 0]
        mids = 0.5 * (xs[1:] + xs[:-1])
        lo = np.concatenate([[xs[0] - (mids[0] - xs[0])], mids])
        hi = np.concatenate([mids, [xs[-1] + (xs[-1] - mids[-1])]])
        x_lo, x_hi = np.full(5, np.nan), np.full(5, np.nan)
        x_lo[order], x_hi[order] = lo, hi
        return cls(b, x_lo, x_hi)


def plane_points(uv_px: npt.ArrayLike, rotation: npt.ArrayLike, position_mm: npt.ArrayLike, fx: float, fy: float,
                 cx: float, cy: float) -> npt.NDArray[np.float64]:
    """Image points (k, 2) back-projected onto the hand frame's z = 0 plane: (k, 2) hand-frame x, y in mm
    (NaN where the ray runs parallel to the plane or meets it behind the camera)."""
    uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
    r = np.asarray(rotation, dtype=np.float64)
    t = np.asarray(position_mm, dtype=np.float64)
    d = np.column_stack([(uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy, np.ones(len(uv))]) @ r  # R^T d per row
    c = -(r.T @ t)  # camera centre in the hand frame
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -c[2] / d[:, 2]
    s = np.where(s > 0, s, np.nan)
    return c[:2] + s[:, None] * d[:, :2]


def finger_reach(mask: MaskBuffer, sectors: FingerSectors, rotation: npt.ArrayLike, position_mm: npt.ArrayLike,
                 fx: float, fy: float, cx: float, cy: float) -> npt.NDArray[np.float64]:
    """(5,) how far the hand outline reaches past each long finger's base joint, along the hand's +y
    (toward the fingertips), in mm on the back-of-hand plane; NaN for the thumb and for a finger whose
    strip the outline does not cross. Intrinsics are those of ``mask``'s resolution."""
    out = np.full(5, np.nan)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return out
    pts = contours[0] if len(contours) == 1 else np.concatenate(contours)
    xy = plane_points(pts.reshape(-1, 2).astype(np.float64), rotation, position_mm, fx, fy, cx, cy)
    ok = np.isfinite(xy[:, 0])
    x, y = xy[ok, 0], xy[ok, 1]
    for r in range(1, 5):
        sel = (x >= sectors.x_lo_mm[r]) & (x < sectors.x_hi_mm[r])
        if sel.any():
            out[r] = float(y[sel].max()) - sectors.base_mm[r, 1]
    return out


def model_reach(points_mm: npt.ArrayLike, radii_mm: npt.ArrayLike, base_y_mm: float, rotation: npt.ArrayLike,
                position_mm: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """What :func:`finger_reach` would read for a finger drawn as capsules: ``points_mm`` (k, J, 3) its
    joint points in the hand frame for k candidate poses, ``radii_mm`` (J,) the capsule radius at each.
    Each point is seen from the camera onto the z = 0 plane (a central projection keeps a segment's
    farthest point at an end) and its radius scaled alike -> (k,) mm past ``base_y_mm``."""
    p = np.asarray(points_mm, dtype=np.float64)
    r = np.asarray(rotation, dtype=np.float64)
    c = -(r.T @ np.asarray(position_mm, dtype=np.float64))
    dz = p[..., 2] - c[2]
    s = np.where(np.abs(dz) > 1e-6, -c[2] / np.where(np.abs(dz) > 1e-6, dz, 1.0), 1.0)  # (k, J)
    y = c[1] + s * (p[..., 1] - c[1]) + s * np.asarray(radii_mm, dtype=np.float64)
    return y.max(axis=-1) - base_y_mm
