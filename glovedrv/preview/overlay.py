"""The preview's camera overlay: the debug overlay plus where each fingertip is and where its angles came from.

:func:`glovedrv.features.overlay.draw_overlay` draws the marker, its axes, the seen tips and the
silhouette hull. On top of that, :func:`draw_preview` marks each fingertip the camera does not
see at the place the estimate puts it (forward kinematics of the estimated angles, projected
through the marker pose): a dashed ring when it is inside the image (hidden behind the hand),
an arrow at the border when it is outside (out of view). A legend names each finger's view,
source strategy and confidence; "NO HAND" is written across a frame whose estimate says the
hand is lost.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.features.aruco import camera_matrix
from glovedrv.features.overlay import TIP_BGR, draw_overlay
from glovedrv.geometry import project, to_camera
from glovedrv.joints import FINGERS
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.types import BGRBuffer, Estimate, Features

JointsHandMm = npt.NDArray[np.float64]  # (5, 4, 3) hand frame, mm (glovedrv.kinematics.forward)
TipsPx = npt.NDArray[np.float64]  # (5, 2) image pixels, NaN where unknown

VIEW_SEEN, VIEW_HIDDEN, VIEW_OUT, VIEW_UNKNOWN = "seen", "hidden", "out of view", "no marker"


def tip_views(features: Features | None, joints_mm: JointsHandMm, camera: CameraProfile,
              image_size: tuple[int, int]) -> tuple[list[str], TipsPx]:
    """Per finger: seen / hidden / out of view / no marker, and the tip's pixel (seen, else projected)."""
    w, h = image_size
    px = np.full((5, 2), np.nan)
    if features is None or features.marker is None:
        return [VIEW_UNKNOWN] * 5, px
    m = features.marker
    cam = to_camera(joints_mm[:, 3], m.rotation, m.position_mm)  # (5, 3) tips in the camera frame
    k = camera_matrix(camera, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        proj = project(cam, k[0, 0], k[1, 1], k[0, 2], k[1, 2])
    views = []
    for i in range(5):
        if features.tip_visible[i]:
            views.append(VIEW_SEEN)
            px[i] = features.tips_px[i]
            continue
        inside = cam[i, 2] > 1.0 and 0 <= proj[i, 0] < w and 0 <= proj[i, 1] < h
        views.append(VIEW_HIDDEN if inside else VIEW_OUT)
        if cam[i, 2] > 1.0:
            px[i] = proj[i]
    return views, px


def _tip_colour(hand: HandProfile | None, finger: str) -> tuple[int, int, int]:
    if hand is None:
        return TIP_BGR[finger]
    r, g, b = (int(v) for v in getattr(hand.markers.tips, finger).color_bgr)
    return r, g, b


def _dashed_ring(img: BGRBuffer, c: npt.NDArray[np.float64], r: int, col: tuple[int, int, int]) -> None:
    for a0 in range(0, 360, 40):
        cv2.ellipse(img, (int(round(c[0])), int(round(c[1]))), (r, r), 0, a0, a0 + 22, col, 2, cv2.LINE_AA)


def _border_arrow(img: BGRBuffer, target: npt.NDArray[np.float64], col: tuple[int, int, int], label: str) -> None:
    h, w = img.shape[:2]
    centre = np.array([w / 2.0, h / 2.0])
    d = target - centre
    if not np.isfinite(d).all() or not d.any():
        return
    s = min((w / 2.0 - 14) / abs(d[0]) if d[0] else np.inf, (h / 2.0 - 14) / abs(d[1]) if d[1] else np.inf)
    tip = centre + d * s
    tail = tip - d / np.linalg.norm(d) * 28
    cv2.arrowedLine(img, (int(tail[0]), int(tail[1])), (int(tip[0]), int(tip[1])), col, 2, cv2.LINE_AA,
                    tipLength=0.4)
    cv2.putText(img, label, (int(tail[0]) - 4, int(tail[1]) - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, col, 1,
                cv2.LINE_AA)


def draw_preview(image: BGRBuffer, features: Features | None, estimate: Estimate, camera: CameraProfile,
                 hand: HandProfile | None, views: list[str], tips_px: TipsPx) -> BGRBuffer:
    """A new image: the debug overlay, the hidden / out-of-view tips, the legend and the hand-lost banner."""
    out = draw_overlay(image, features, camera, hand) if features is not None else image.copy()
    h, w = out.shape[:2]
    for i, f in enumerate(FINGERS):
        col = _tip_colour(hand, f)
        if views[i] == VIEW_HIDDEN:
            _dashed_ring(out, tips_px[i], 9, col)
            cv2.putText(out, f[0].upper() + "?", (int(tips_px[i][0]) + 10, int(tips_px[i][1]) - 10),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.45, col, 1, cv2.LINE_AA)
        elif views[i] == VIEW_OUT:
            _border_arrow(out, tips_px[i], col, f[0].upper())
    y0 = h - 8 - 16 * len(FINGERS)
    band = out[y0 - 6:, :230]
    band[:] = (band * 0.45).astype(np.uint8)
    for i, f in enumerate(FINGERS):
        st = estimate.fingers.get(f)
        text = f"{f:<6} {views[i]:<11} {st.source if st else '-':<12} {st.confidence if st else 0.0:.2f}"
        cv2.putText(out, text, (6, y0 + 16 * i + 10), cv2.FONT_HERSHEY_PLAIN, 0.9, _tip_colour(hand, f), 1,
                    cv2.LINE_AA)
    if not estimate.hand_present:
        cv2.putText(out, "NO HAND", (w // 2 - 90, h // 2), cv2.FONT_HERSHEY_SIMPLEX, 1.4, (0, 0, 255), 3,
                    cv2.LINE_AA)
    return out
