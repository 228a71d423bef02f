"""The palm's faces as textures: smooth skin shading, knuckles, tendons and the ArUco marker.

Each face (the back of the hand, and the palm side) is painted once, at start-up,
into a texture laid out in the hand frame's xy plane (``px_per_mm`` pixels per
mm, +y up). Per frame the texture is warped onto the face with one ROI-limited
``warpPerspective`` (a plane-to-image homography) and alpha-blended, which is
cheaper than drawing the details one by one and shades smoothly.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.profile.models import HandProfile
from glovedrv.render import aruco as aruco_mod
from glovedrv.render.scene import MIN_Z_MM, Lens

F64 = npt.NDArray[np.float64]
MARGIN_MM = 2.0
PALM_SIDE_TINT_BGR = (150.0, 160.0, 235.0)  # the palm side is pinker than the back


ANTIALIAS_SIGMA_TEXELS = 0.8


class PalmTexture:
    """One face of the palm slab at hand-frame ``z_mm``, as a BGRA texture."""

    def __init__(self, hand: HandProfile, joints_hand_mm: F64, *, z_mm: float, back: bool, aruco: bool,
                 px_per_mm: float) -> None:
        self.z_mm = float(z_mm)
        s = float(px_per_mm)
        outline = np.asarray(hand.palm.outline_mm, dtype=float)
        lo, hi = outline.min(axis=0) - MARGIN_MM, outline.max(axis=0) + MARGIN_MM
        w, h = int(np.ceil((hi[0] - lo[0]) * s)), int(np.ceil((hi[1] - lo[1]) * s))
        self._lo, self._s, self._size = lo, s, (w, h)

        def to_tex(xy: F64) -> F64:  # hand mm -> texture pixel coordinates (pixel centres at integers)
            xy = np.asarray(xy, dtype=float)
            return np.stack([(xy[..., 0] - lo[0]) * s - 0.5, (lo[1] + h / s - xy[..., 1]) * s - 0.5], axis=-1)

        ss = 4  # supersampled outline for a clean anti-aliased alpha edge
        big = np.zeros((h * ss, w * ss), np.uint8)
        cv2.fillPoly(big, [np.rint((to_tex(outline) + 0.5) * ss - 0.5).astype(np.int32)], 255, cv2.LINE_AA)
        alpha = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
        inside = (alpha > 127).astype(np.uint8)
        dist_mm = cv2.distanceTransform(inside, cv2.DIST_L2, 5) / s
        # rounded edges: darker toward the outline; a broad highlight toward the light (upper left)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        centre = to_tex(outline.mean(axis=0))
        span = max(w, h)
        shade = 0.80 + 0.20 * np.clip(dist_mm / 14.0, 0.0, 1.0) ** 0.6
        shade += 0.05 * (-(xx - centre[0]) * 0.45 - (yy - centre[1]) * 0.89) / span
        lift = np.zeros((h, w), np.float32)
        mps = joints_hand_mm[1:, 0, :2]
        radii = np.array([getattr(hand.fingers, f).radii_mm.proximal for f in ("index", "middle", "ring", "little")])
        if back:
            for (x, y), r in zip(mps, radii, strict=True):  # knuckles: soft bumps over the MP joints
                c = to_tex(np.array([x, y - 0.3 * r]))
                cv2.ellipse(lift, (int(c[0]), int(c[1])), (int(0.8 * r * s), int(0.55 * r * s)), 0, 0, 360, 0.14, -1)
            wrist = to_tex(np.array([outline[:, 0].mean(), lo[1]]))
            for (x, y), r in zip(mps, radii, strict=True):  # extensor tendons fanning out to the knuckles
                c = to_tex(np.array([x, y - 0.6 * r]))
                cv2.line(lift, (int(wrist[0] + 0.25 * (c[0] - wrist[0])), int(wrist[1])), (int(c[0]), int(c[1])),
                         0.05, max(1, int(2.2 * s)), cv2.LINE_AA)
        else:
            for k in range(3):  # palm creases
                y = lo[1] + (0.35 + 0.18 * k) * (hi[1] - lo[1])
                a, b = to_tex(np.array([lo[0] + 0.15 * (hi[0] - lo[0]), y - 4 * k])), to_tex(np.array([hi[0] - 5, y]))
                cv2.line(lift, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), -0.06, max(1, int(0.8 * s)),
                         cv2.LINE_AA)
        lift = cv2.GaussianBlur(lift, (0, 0), 1.2 * s)
        base = np.asarray(hand.skin.color_bgr, dtype=np.float32)
        if not back:
            base = 0.75 * base + 0.25 * np.asarray(PALM_SIDE_TINT_BGR, np.float32)
        bgr = np.clip(base[None, None, :] * (shade + lift)[..., None], 0, 255)
        tex = np.dstack([bgr, alpha.astype(np.float32)]).astype(np.uint8)
        if back and aruco:
            spec = hand.markers.aruco
            paper, half = aruco_mod.marker_texture(spec)
            corners = aruco_mod.square_corners_mm(spec.center_mm, half)[:, :2]
            n = paper.shape[0]
            src = np.array([[0, 0], [n, 0], [n, n], [0, n]], np.float32) - 0.5
            dst = to_tex(corners).astype(np.float32)
            hm = cv2.getPerspectiveTransform(src, dst)
            warped = cv2.warpPerspective(paper, hm, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            cover = cv2.warpPerspective(np.full((n, n), 255, np.uint8), hm, (w, h), flags=cv2.INTER_LINEAR)
            a = cover.astype(np.float32)[..., None] / 255.0
            tex[..., :3] = np.clip(warped * a + tex[..., :3] * (1 - a), 0, 255).astype(np.uint8)
        # anti-alias prefilter: the texture is sampled at ~1.6 texels per image pixel, and bilinear
        # minification of sharp module edges shifts them by up to ~0.13 px with the sub-pixel phase
        tex = cv2.GaussianBlur(tex, (0, 0), ANTIALIAS_SIGMA_TEXELS)
        self.texture = np.ascontiguousarray(tex)
        w0, h0 = self._size
        # hand-frame points of the texture's outer corners (pixel edges), for the homography
        self._corners_mm = np.array([[lo[0], lo[1] + h0 / s], [lo[0] + w0 / s, lo[1] + h0 / s],
                                     [lo[0] + w0 / s, lo[1]], [lo[0], lo[1]]])
        self._src = np.array([[0, 0], [w0, 0], [w0, h0], [0, h0]], np.float32) - 0.5

    def draw(self, img: npt.NDArray[np.uint8], lens: Lens, rot: F64, pos: F64, face_px: F64, gain: float) -> None:
        """Warp onto ``img`` within the bounding box of the projected face outline ``face_px`` (M, 2)."""
        ih, iw = img.shape[:2]
        x0, y0 = max(int(np.floor(face_px[:, 0].min())) - 1, 0), max(int(np.floor(face_px[:, 1].min())) - 1, 0)
        x1 = min(int(np.ceil(face_px[:, 0].max())) + 2, iw)
        y1 = min(int(np.ceil(face_px[:, 1].max())) + 2, ih)
        if x1 - x0 < 2 or y1 - y0 < 2:
            return
        pts = np.column_stack([self._corners_mm, np.full(4, self.z_mm)]) @ rot.T + pos
        if (pts[:, 2] <= MIN_Z_MM).any():
            return
        dst = (lens.project(pts) - [x0, y0]).astype(np.float32)
        hm = cv2.getPerspectiveTransform(self._src, dst)
        warped = cv2.warpPerspective(self.texture, hm, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_CONSTANT)
        a = warped[..., 3:4].astype(np.float32) * (1.0 / 255.0)
        roi = img[y0:y1, x0:x1]
        roi[:] = np.clip(warped[..., :3] * (a * gain) + roi * (1.0 - a), 0, 255).astype(np.uint8)
