"""The back-of-hand ArUco marker: its printed texture and its corners on the hand.

The marker lies on the back of the hand (hand-frame plane z = ``center_mm[2]``),
its x axis along hand +x and its "up" toward hand +y, exactly as OpenCV's
``estimatePoseSingleMarkers`` object points, so a detector's pose *is* the hand
frame. ``side_mm`` is the black square's side; the print adds a white quiet
border of :data:`QUIET_MODULES` modules around it.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.errors import ProfileError
from glovedrv.profile.models import ArucoMarker

QUIET_MODULES = 1.0  # white border around the black square, in marker modules (cells)
PX_PER_MODULE = 10  # texture resolution
PAPER_BGR = (236, 240, 242)  # slightly warm white paper
INK_BGR = (28, 26, 26)


def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """``DICT_4X4_50`` etc. -> the OpenCV dictionary; ProfileError for an unknown name."""
    code = getattr(cv2.aruco, name, None) if name.startswith("DICT_") else None
    if not isinstance(code, int):
        raise ProfileError(f"unknown ArUco dictionary {name!r} (use an OpenCV name such as DICT_4X4_50)",
                           key="markers.aruco.dictionary")
    return cv2.aruco.getPredefinedDictionary(code)


def marker_modules(dictionary: cv2.aruco.Dictionary) -> int:
    """Cells across the black square: data bits + a one-cell black border on each side."""
    return int(dictionary.markerSize) + 2


def marker_texture(spec: ArucoMarker) -> tuple[npt.NDArray[np.uint8], float]:
    """(texture (S, S, 3) uint8 BGR incl. the quiet border, half-width of the printed square in mm)."""
    d = aruco_dictionary(spec.dictionary)
    if spec.id >= d.bytesList.shape[0]:
        raise ProfileError(f"id {spec.id} is not in {spec.dictionary} (it has {d.bytesList.shape[0]} markers)",
                           key="markers.aruco.id")
    mods = marker_modules(d)
    inner = cv2.aruco.generateImageMarker(d, spec.id, mods * PX_PER_MODULE, borderBits=1)
    q = int(round(QUIET_MODULES * PX_PER_MODULE))
    full = cv2.copyMakeBorder(inner, q, q, q, q, cv2.BORDER_CONSTANT, value=255)
    tex = np.where(full[..., None] > 127, np.array(PAPER_BGR, np.uint8), np.array(INK_BGR, np.uint8))
    half = spec.side_mm / 2 * (mods + 2 * QUIET_MODULES) / mods
    return np.ascontiguousarray(tex.astype(np.uint8)), half


def square_corners_mm(center_mm: npt.ArrayLike, half_mm: float) -> npt.NDArray[np.float64]:
    """(4, 3) hand-frame corners in OpenCV order: top-left, top-right, bottom-right, bottom-left."""
    c = np.asarray(center_mm, dtype=float)
    return c + np.array([[-half_mm, half_mm, 0.0], [half_mm, half_mm, 0.0],
                         [half_mm, -half_mm, 0.0], [-half_mm, -half_mm, 0.0]])


def warp_onto(img: npt.NDArray[np.uint8], tex: npt.NDArray[np.uint8], quad_px: npt.NDArray[np.float64],
              gain: float = 1.0) -> None:
    """Paste ``tex`` so its corners land on ``quad_px`` (4, 2) (OpenCV order), only inside its bounding box."""
    h, w = img.shape[:2]
    x0 = max(int(np.floor(quad_px[:, 0].min())), 0)
    y0 = max(int(np.floor(quad_px[:, 1].min())), 0)
    x1 = min(int(np.ceil(quad_px[:, 0].max())) + 1, w)
    y1 = min(int(np.ceil(quad_px[:, 1].max())) + 1, h)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return
    s = tex.shape[0]
    src = np.array([[0, 0], [s, 0], [s, s], [0, s]], dtype=np.float32) - 0.5
    dst = (quad_px - [x0, y0]).astype(np.float32)
    hmat = cv2.getPerspectiveTransform(src, dst)
    roi = img[y0:y1, x0:x1]
    if gain != 1.0:
        tex = cv2.convertScaleAbs(tex, alpha=gain)
    # warp texture and a coverage mask; blend the mask's anti-aliased edge
    out = cv2.warpPerspective(tex, hmat, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    cover = np.full((s, s), 255, np.uint8)
    cov = cv2.warpPerspective(cover, hmat, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT)
    a = cov.astype(np.float32)[..., None] * (1.0 / 255.0)
    roi[:] = (out * a + roi * (1.0 - a)).astype(np.uint8)
