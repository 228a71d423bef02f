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
# a finger's strip is this share of the spacing to its nearest neighbour to each side: narrow, so a spread
# neighbour (radius ~9 mm) reaches into it only when it comes within ~13 mm of the finger's axis
STRIP_SHARE = 0.25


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

    Finger ``r``'s strip runs from its base joint ``base_mm[r]`` along its rest direction ``dir_xy[r]``
    (the finger's splay: a little finger points away from the ring finger), ``half_width_mm[r]`` to
    each side (:data:`STRIP_SHARE` of the spacing to the nearest neighbouring base). The thumb's row is
    NaN (not read).
    """

    base_mm: npt.NDArray[np.float64]  # (5, 3)
    dir_xy: npt.NDArray[np.float64]  # (5, 2) unit
    half_width_mm: npt.NDArray[np.float64]  # (5,)

    @classmethod
    def from_profile(cls, hand: HandProfile) -> FingerSectors:
        from glovedrv.kinematics import HandFk, HandGeometry

        geom = HandGeometry.from_profile(hand)
        base = HandFk(geom).hand(np.zeros((5, 4)))[:, 0]
        d = np.asarray(geom.base_rot, dtype=float)[:, :2, 1].copy()  # rest direction (y_b), canonical frame
        if geom.mirror:
            d[:, 0] *= -1.0
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        xs = base[1:, 0]
        gaps = np.abs(xs[:, None] - xs[None, :]) + np.eye(4) * 1e9
        half = np.full(5, np.nan)
        half[1:] = STRIP_SHARE * gaps.min(axis=1)
        d[0] = np.nan
        return cls(base, d, half)

    def along_across(self, xy: npt.NDArray[np.float64], row: int) -> tuple[npt.NDArray[np.float64],
                                                                           npt.NDArray[np.float64]]:
        """Plane points (..., 2) -> (distance along finger ``row``'s rest direction from its base, across)."""
        d = self.dir_xy[row]
        rel = xy - self.base_mm[row, :2]
        return rel[..., 0] * d[0] + rel[..., 1] * d[1], rel[..., 0] * d[1] - rel[..., 1] * d[0]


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
    """(5,) how far the hand outline reaches past each long finger's base joint inside its strip
    (:class:`FingerSectors`), in mm on the back-of-hand plane; NaN for the thumb and for a finger whose
    strip the outline does not cross. Intrinsics are those of ``mask``'s resolution."""
    out = np.full(5, np.nan)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return out
    pts = contours[0] if len(contours) == 1 else np.concatenate(contours)
    xy = plane_points(pts.reshape(-1, 2).astype(np.float64), rotation, position_mm, fx, fy, cx, cy)
    xy = xy[np.isfinite(xy[:, 0])]
    # the four long fingers at once: (k, 4) along / across, element by element as FingerSectors.along_across
    d = sectors.dir_xy[1:]
    rx = xy[:, :1] - sectors.base_mm[1:, 0]
    ry = xy[:, 1:] - sectors.base_mm[1:, 1]
    along = rx * d[:, 0] + ry * d[:, 1]
    sel = np.abs(rx * d[:, 1] - ry * d[:, 0]) < sectors.half_width_mm[1:]
    hit = sel.any(axis=0)
    if hit.any():
        best = np.where(sel, along, -np.inf).max(axis=0)
        out[1:][hit] = best[hit]
    return out
