"""Fingers outside the image, told apart from fingers hidden by the hand.

A fingertip the front end does not detect is either **hidden** (behind the hand or another finger:
the silhouette strategies and the tables read it) or **outside the image** (the hand is near the
border, the finger reaches past it). The silhouette of a finger cut by the border says nothing about
its flexion -- it only shrinks the hand's area and hull, which the tables would read as a curling
finger -- so such a finger keeps its last well-supported answer instead.

A hidden finger is *out of view* in a frame when both hold:

1. its previous answer, placed with this frame's marker pose, puts the tip beyond the image border
   or within ``border_margin_px`` of it (the projected tip has left, or is leaving, the image);
2. the hand mask touches the image border near where the finger's projected polyline (base, two
   joints, tip) leaves the image -- within ``contact_radii`` (0.6) x the finger's radius in pixels plus
   ``contact_px`` (``Features.mask_border_px``): the finger's silhouette is cut by the border.
   Without that contact the finger has come back into the image (curled, or the hand moved) and is
   left to the other strategies.

It then keeps that previous answer's angles with source ``out_of_view`` and a confidence falling by
``decay_per_frame`` per frame out of view (from the last answer's confidence, at least
``min_confidence``): a consumer sees a finger that is there but not looked at. A finger with no
previous answer that passes the test (the hand came in with its fingertips outside the image), or
whose previous answer does not while its outstretched pose does (it was read curled, but the mask
runs off the image along it), gets the outstretched pose (the profile's lower limits, abduction 0)
with confidence ``outstretched_confidence``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.features.aruco import camera_matrix
from glovedrv.geometry import project, to_camera
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.joints import FINGERS
from glovedrv.kinematics import HandFk, HandGeometry
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.temporal.hold import rest_pose

log = logging.getLogger(__name__)

Arr = npt.NDArray[np.float64]

SOURCE = "out_of_view"


@dataclass(frozen=True)
class OutOfViewSettings:
    border_margin_px: float = 6.0  # a projected tip this near the border (or beyond) counts as leaving
    contact_radii: float = 0.6  # the mask must touch the border within this many finger radii ...
    contact_px: float = 3.0  # ... plus this many pixels of the finger's exit point
    outstretched_confidence: float = 0.3
    decay_per_frame: float = 0.97  # confidence x this per frame out of view
    min_confidence: float = 0.05


def exit_point(poly_px: Arr, width: int, height: int) -> Arr | None:
    """Where the polyline ``poly_px`` (k, 2) first leaves the image [0, w-1] x [0, h-1]; None if it never does."""
    lo, hi = np.array([0.0, 0.0]), np.array([width - 1.0, height - 1.0])
    inside = np.all((poly_px >= lo) & (poly_px <= hi), axis=1)
    if inside.all():
        return None
    k = int(np.argmin(inside)) if inside[0] else 0
    if k == 0:
        return np.clip(poly_px[0], lo, hi)  # starts outside: the nearest border point of its start
    a, b = poly_px[k - 1], poly_px[k]
    d = b - a
    t = 1.0
    for j in (0, 1):  # the largest step along a -> b that stays inside, per axis
        if d[j] > 0 and b[j] > hi[j]:
            t = min(t, (hi[j] - a[j]) / d[j])
        elif d[j] < 0 and b[j] < lo[j]:
            t = min(t, (lo[j] - a[j]) / d[j])
    return np.clip(a + max(t, 0.0) * d, lo, hi)


class OutOfViewStrategy:
    """OcclusionStrategy ``out_of_view``: hidden fingers whose tip is outside the image keep their answer."""

    name = SOURCE

    def __init__(self, hand: HandProfile, camera: CameraProfile, settings: OutOfViewSettings | None = None) -> None:
        self.hand, self.camera = hand, camera
        self.settings = settings or OutOfViewSettings()
        geom = HandGeometry.from_profile(hand)
        self.fk = HandFk(geom)
        self.radius_mm = np.asarray(geom.radii, dtype=float)[:, 2]  # (5,) distal segment radius
        self.outstretched = rest_pose(hand)
        self._k: dict[int, Arr] = {}
        self.reset()

    def reset(self) -> None:
        self._frames_out = [0] * 5

    def _intrinsics(self, width: int) -> tuple[float, float, float, float]:
        k = self._k.get(width)
        if k is None:
            k = self._k[width] = camera_matrix(self.camera, width)
        return float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])

    def out_of_view(self, ctx: EstimationContext, previous_deg: Arr) -> list[bool]:
        """Per finger row: is it out of view in this frame, given its previous angles ``previous_deg`` (5, 4)?"""
        f = ctx.features
        border = f.mask_border_px
        if f.marker is None or border is None or len(border) == 0:
            return [False] * 5
        w, h = f.image_size
        pts = to_camera(self.fk.hand(previous_deg), f.marker.rotation, f.marker.position_mm)  # (5, 4, 3)
        if (pts[..., 2] <= 1.0).any():
            return [False] * 5
        fx, fy, cx, cy = self._intrinsics(w)
        uv = project(pts, fx, fy, cx, cy)
        r_px = self.radius_mm * fx / np.maximum(pts[:, 3, 2], 1.0)  # (5,) the distal radius at the tip's depth
        s = self.settings
        m = s.border_margin_px
        out = []
        for r in range(5):
            tip = uv[r, 3]
            leaving = tip[0] < m or tip[1] < m or tip[0] > w - 1 - m or tip[1] > h - 1 - m
            if not leaving:
                out.append(False)
                continue
            ext = exit_point(uv[r], w, h)
            if ext is None:  # within the margin but inside: the border point nearest the tip
                ext = np.array([0.0 if tip[0] < m else (w - 1.0 if tip[0] > w - 1 - m else tip[0]),
                                0.0 if tip[1] < m else (h - 1.0 if tip[1] > h - 1 - m else tip[1])])
            d2 = ((border - ext) ** 2).sum(axis=1).min()
            out.append(bool(d2 <= (s.contact_radii * r_px[r] + s.contact_px) ** 2))
        return out

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        f = ctx.features
        if not fingers or f.marker is None or f.mask_border_px is None or len(f.mask_border_px) == 0:
            self._frames_out = [0] * 5
            return {}
        prev = ctx.history[-1] if ctx.history else None
        flags = self.out_of_view(ctx, prev.angles_deg) if prev is not None else [False] * 5
        stretched = self.out_of_view(ctx, self.outstretched) if not all(flags[r] for r in fingers) else flags
        s = self.settings
        out: dict[int, FingerAnswer] = {}
        for r in range(5):
            if r not in fingers or not (flags[r] or stretched[r]):
                self._frames_out[r] = 0
                continue
            n = self._frames_out[r] = self._frames_out[r] + 1
            if flags[r] and prev is not None:
                state = prev.fingers.get(FINGERS[r])
                c0 = float(state.confidence) if state is not None else s.outstretched_confidence
                angles = np.array(prev.angles_deg[r], dtype=float)
            else:
                c0, angles = s.outstretched_confidence, self.outstretched[r].copy()
            conf = max(s.min_confidence, c0 * s.decay_per_frame)
            out[r] = FingerAnswer(angles, SOURCE, conf, {"frames_out_of_view": n})
        return out


@hookimpl
def glovedrv_register_occlusion_strategies(register: Register) -> None:
    """Built-in plugin: ``out_of_view``, with the default :class:`OutOfViewSettings`."""
    register(SOURCE, lambda ctx: OutOfViewStrategy(ctx.hand, ctx.camera))
