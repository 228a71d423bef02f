"""A hand-drawn test scene for the front end (no renderer needed): a flat hand of the
profile's palm outline and straight fingers as thick segments, tip discs in the marker
colours and the ArUco marker, projected through the camera profile, with its truth.

It is a cartoon, not the synthetic camera (glovedrv.render): the tests and the benchmark
use it to exercise the front end's geometry on exactly known images.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.features.aruco import aruco_dictionary
from glovedrv.geometry import hand_rotation, project
from glovedrv.joints import FINGERS
from glovedrv.kinematics import HandGeometry, forward
from glovedrv.profile.models import CameraProfile, HandProfile

SS = 4  # supersampling factor of the drawing (anti-aliased edges after INTER_AREA)


@dataclass(frozen=True)
class DrawnScene:
    image: npt.NDArray[np.uint8]  # (H, W, 3) BGR
    mask: npt.NDArray[np.uint8]  # (H, W) 0/255 true hand silhouette (markers included)
    tips_px: npt.NDArray[np.float64]  # (5, 2) tip disc centres
    tip_visible: npt.NDArray[np.bool_]  # (5,) drawn or not
    corners_px: npt.NDArray[np.float64]  # (4, 2) ArUco corners, OpenCV order
    rotation: npt.NDArray[np.float64]  # (3, 3) hand -> camera
    position_mm: npt.NDArray[np.float64]  # (3,)


def draw_scene(hand: HandProfile, camera: CameraProfile, *, rotation_deg: tuple[float, float, float] = (0, 0, 0),
               position_mm: tuple[float, float, float] = (0, 0, 350), hidden: tuple[str, ...] = (),
               angles_deg: npt.ArrayLike | None = None, noise_sigma: float = 0.0, background: str = "plain",
               seed: int = 0) -> DrawnScene:
    """Draw one frame. ``hidden`` lists fingers drawn without their tip marker; ``background``
    is ``plain`` (grey), ``clutter`` (random rectangles of saturated and skin-like colours
    away from the hand) or ``noise`` (per-pixel noise)."""
    rng = np.random.default_rng(seed)
    w, h = camera.width, camera.height
    i = camera.intrinsics
    fx, fy, cx, cy = i.fx * SS, i.fy * SS, (i.cx + 0.5) * SS - 0.5, (i.cy + 0.5) * SS - 0.5
    r = hand_rotation(rotation_deg)
    t = np.asarray(position_mm, dtype=float)

    def px(p_hand: npt.ArrayLike) -> npt.NDArray[np.float64]:
        return project(np.asarray(p_hand, dtype=float) @ r.T + t, fx, fy, cx, cy)

    big = np.full((h * SS, w * SS, 3), 90, np.uint8)
    if background == "noise":
        big = rng.integers(0, 256, (h, w, 3), dtype=np.uint8).repeat(SS, 0).repeat(SS, 1)
    elif background == "clutter":
        for _ in range(12):
            col = [int(v) for v in rng.integers(0, 256, 3)]
            x0, y0 = int(rng.integers(0, w * SS)), int(rng.integers(0, h * SS))
            cv2.rectangle(big, (x0, y0), (x0 + int(rng.integers(20, 80)) * SS, y0 + int(rng.integers(20, 80)) * SS),
                          col, -1)
    mask = np.zeros((h * SS, w * SS), np.uint8)
    skin = tuple(int(v) for v in hand.skin.color_bgr)
    z_back = hand.palm.back_z_mm
    outline = np.asarray(hand.palm.outline_mm, dtype=float)
    pal = px(np.c_[outline, np.full(len(outline), z_back)])
    geom = HandGeometry.from_profile(hand)
    ang = np.zeros((5, 4)) if angles_deg is None else np.asarray(angles_deg, dtype=float)
    joints = forward(ang, geom)  # (5, 4, 3) hand frame
    joints[..., 2] = z_back  # a flat cartoon: fingers drawn in the back-of-hand plane
    layer_masks = []
    for canvas, colour in ((big, skin), (mask, 255)):
        cv2.fillPoly(canvas, [np.round(pal * 16).astype(np.int32)], colour, cv2.LINE_8, 4)
        for k in range(5):
            pts = px(joints[k])
            for j in range(3):
                rad = float(geom.radii[k, j]) * fx / t[2]
                cv2.line(canvas, tuple(np.round(pts[j]).astype(int)), tuple(np.round(pts[j + 1]).astype(int)),
                         colour, max(1, int(round(2 * rad))))
        layer_masks.append(canvas)
    tips = np.full((5, 2), np.nan)
    vis = np.zeros(5, bool)
    rad_tip = hand.markers.tips.radius_mm
    for k, f in enumerate(FINGERS):
        if f in hidden:
            continue
        c_h = joints[k, 3]
        c = px(c_h)
        rpx = rad_tip * fx / (c_h @ r[2] + t[2])
        col = tuple(int(v) for v in getattr(hand.markers.tips, f).color_bgr)
        cv2.circle(big, tuple(np.round(c * 16).astype(int)), int(round(rpx * 16)), col, -1, cv2.LINE_8, 4)
        cv2.circle(mask, tuple(np.round(c * 16).astype(int)), int(round(rpx * 16)), 255, -1, cv2.LINE_8, 4)
        tips[k] = (c + 0.5) / SS - 0.5
        vis[k] = True
    # the ArUco marker, warped onto the back of the hand (white border of one cell around it)
    a = hand.markers.aruco
    n_cells = {"4X4": 6, "5X5": 7, "6X6": 8, "7X7": 9}.get(a.dictionary[5:8], 6)
    cell_px = 40
    img_m = cv2.aruco.generateImageMarker(aruco_dictionary(a.dictionary), a.id, n_cells * cell_px)
    img_m = cv2.copyMakeBorder(img_m, cell_px, cell_px, cell_px, cell_px, cv2.BORDER_CONSTANT, value=255)
    s = a.side_mm / 2.0
    cz = a.center_mm[2]
    sq = np.array([[-s, s], [s, s], [s, -s], [-s, -s]]) + np.asarray(a.center_mm[:2])
    corners_big = px(np.c_[sq, np.full(4, cz)])
    q = s * (n_cells + 2) / n_cells
    outer = px(np.c_[np.array([[-q, q], [q, q], [q, -q], [-q, -q]]) + np.asarray(a.center_mm[:2]), np.full(4, cz)])
    sz = img_m.shape[0]
    hmat = cv2.getPerspectiveTransform(np.float32([[0, 0], [sz, 0], [sz, sz], [0, sz]]) - 0.5,
                                       outer.astype(np.float32))
    warped = cv2.warpPerspective(cv2.cvtColor(img_m, cv2.COLOR_GRAY2BGR), hmat, (w * SS, h * SS),
                                 flags=cv2.INTER_LINEAR)
    wmask = cv2.warpPerspective(np.full((sz, sz), 255, np.uint8), hmat, (w * SS, h * SS), flags=cv2.INTER_NEAREST)
    big[wmask > 0] = warped[wmask > 0]
    mask[wmask > 0] = 255
    img = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    if noise_sigma > 0:
        img = np.clip(img + rng.normal(0, noise_sigma, img.shape), 0, 255).astype(np.uint8)
    m = cv2.resize(mask, (w, h), interpolation=cv2.INTER_AREA)
    m = np.where(m >= 128, 255, 0).astype(np.uint8)
    return DrawnScene(img, m, tips, vis, (corners_big + 0.5) / SS - 0.5, r, t)
