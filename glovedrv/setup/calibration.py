"""Camera step of setup: a ChArUco board to print, board detection, intrinsic calibration.

The board is OpenCV's ChArUco board (a chessboard whose white squares carry
ArUco markers), so a view where only part of the board is visible, or is seen
steeply, still yields identified corners. Calibration is ``cv2.calibrateCamera``
on the ChArUco corners of several views (OpenCV 5's ``CharucoDetector`` path).

For tests and demos, :func:`render_board_view` renders what a camera with known
intrinsics, distortion and pose would see: the board image mapped by the
homography ``K [r1 r2 t]`` (supersampled 2x, then distortion applied by remapping).

Units: board sizes in mm, image coordinates in pixels (OpenCV convention: pixel
centres at integers), rotations as Rodrigues vectors in radians only inside the
OpenCV calls; the public pose helper takes degrees.
"""

from __future__ import annotations

import logging
import os
import re
import struct
import tempfile
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.capture.images import decode_image_file
from glovedrv.errors import CaptureError, UsageError
from glovedrv.interfaces import CaptureSource, SourceState
from glovedrv.profile.models import CameraProfile, Intrinsics

log = logging.getLogger(__name__)

GrayImage = npt.NDArray[np.uint8]  # (h, w) uint8
MIN_CORNERS_PER_VIEW = 8
MIN_VIEWS = 5


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: squares_x by squares_y chessboard squares, markers inside the white ones."""

    squares_x: int = 7
    squares_y: int = 5
    square_mm: float = 30.0
    marker_mm: float = 22.0
    dictionary: str = "DICT_5X5_50"  # not the hand marker's DICT_4X4_50, so neither is mistaken for the other

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise UsageError(f"board {self.squares_x}x{self.squares_y}: need at least 3x3 squares")
        if not (0 < self.marker_mm < self.square_mm):
            raise UsageError(f"board marker side {self.marker_mm} mm must be > 0 and < the square side "
                             f"{self.square_mm} mm")
        if not hasattr(cv2.aruco, self.dictionary):
            raise UsageError(f"unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_4X4_50)")
        n_markers = (self.squares_x * self.squares_y) // 2
        m = re.fullmatch(r"DICT_\d+X\d+_(\d+)", self.dictionary)
        dict_size = int(m.group(1)) if m else 1 << 30
        if n_markers > dict_size:
            raise UsageError(f"board {self.squares_x}x{self.squares_y} needs {n_markers} markers; "
                             f"{self.dictionary} has {dict_size}")

    @property
    def size_mm(self) -> tuple[float, float]:
        return self.squares_x * self.square_mm, self.squares_y * self.square_mm

    def board(self) -> cv2.aruco.CharucoBoard:
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_mm, self.marker_mm, d)

    @property
    def corner_count(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)


@dataclass(frozen=True)
class BoardImage:
    """The board drawn flat: ``image`` (h, w) uint8, ``px_per_mm``, board origin at (margin_px, margin_px)."""

    image: GrayImage
    px_per_mm: float
    margin_px: int


def board_image(spec: BoardSpec, px_per_mm: float = 8.0, margin_mm: float = 10.0) -> BoardImage:
    """The board at about ``px_per_mm`` (whole pixels per square), in a white quiet zone of ``margin_mm``."""
    square_px = max(4, int(round(spec.square_mm * px_per_mm)))  # whole pixels per square: exact geometry
    ppm = square_px / spec.square_mm
    margin = int(round(margin_mm * ppm))
    w, h = spec.squares_x * square_px, spec.squares_y * square_px
    img = spec.board().generateImage((w + 2 * margin, h + 2 * margin), marginSize=margin, borderBits=1)
    return BoardImage(img, ppm, margin)


def write_board_png(path: str | os.PathLike[str], spec: BoardSpec = BoardSpec(), dpi: float = 300.0) -> Path:
    """Write the board as a PNG to print at 100 % scale (``dpi`` pixels per inch), with a caption."""
    if not (50 <= dpi <= 1200):
        raise UsageError(f"--dpi {dpi:g}: expected 50..1200")
    ppm = dpi / 25.4
    b = board_image(spec, px_per_mm=ppm, margin_mm=12.0)
    caption_h = int(round(10 * ppm))
    page = np.full((b.image.shape[0] + caption_h, b.image.shape[1]), 255, np.uint8)
    page[: b.image.shape[0]] = b.image
    text = (f"glovedrv ChArUco {spec.squares_x}x{spec.squares_y}, square {spec.square_mm:g} mm, "
            f"marker {spec.marker_mm:g} mm, {spec.dictionary}. Print at 100% ({dpi:g} dpi); measure a square.")
    font = cv2.FONT_HERSHEY_SIMPLEX
    (tw, _), _ = cv2.getTextSize(text, font, 1.0, 2)
    scale = min((page.shape[1] - 2 * b.margin_px) / tw, 0.4 * caption_h / 22.0)  # fit the width
    cv2.putText(page, text, (b.margin_px, b.image.shape[0] + caption_h // 3), font, scale, 0,
                max(1, int(round(scale * 2))), cv2.LINE_AA)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(".png", page, [cv2.IMWRITE_PNG_COMPRESSION, 6])
    if not ok:
        raise UsageError(f"{p}: cannot encode PNG")
    atomic_write_bytes(p, png_with_dpi(buf.tobytes(), dpi))
    return p


def png_with_dpi(png: bytes, dpi: float) -> bytes:
    """Insert a pHYs chunk (pixels per metre) after IHDR, so printers and viewers know the true size."""
    ppm = int(round(dpi / 0.0254))
    body = b"pHYs" + struct.pack(">IIB", ppm, ppm, 1)
    chunk = struct.pack(">I", 9) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
    ihdr_end = 8 + 4 + 4 + 13 + 4  # signature, length, type, IHDR data, CRC
    return png[:ihdr_end] + chunk + png[ihdr_end:]


def atomic_write_bytes(p: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@dataclass(frozen=True)
class BoardView:
    """ChArUco corners found in one image: ``corners_px`` (N, 2) float32 pixels, ``ids`` (N,) int32."""

    corners_px: npt.NDArray[np.float32]
    ids: npt.NDArray[np.int32]
    image_size: tuple[int, int]  # (width, height)
    name: str = ""


def detect_board(image: npt.NDArray[np.uint8], spec: BoardSpec, name: str = "") -> BoardView | None:
    """The board's corners in ``image`` (BGR or gray), or None with fewer than MIN_CORNERS_PER_VIEW."""
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    det = cv2.aruco.CharucoDetector(spec.board())
    corners, ids, _, _ = det.detectBoard(gray)
    if ids is None or len(ids) < MIN_CORNERS_PER_VIEW:
        return None
    return BoardView(corners.reshape(-1, 2).astype(np.float32), ids.reshape(-1).astype(np.int32),
                     (gray.shape[1], gray.shape[0]), name)


@dataclass(frozen=True)
class Calibration:
    """Result of :func:`calibrate`. ``camera_matrix`` (3, 3) px; ``distortion`` OpenCV order."""

    camera_matrix: npt.NDArray[np.float64]
    distortion: npt.NDArray[np.float64]
    image_size: tuple[int, int]  # (width, height)
    rms_px: float  # RMS reprojection error over all corners
    views_used: int
    per_view_rms_px: tuple[float, ...] = field(default=())

    @property
    def fx(self) -> float:
        return float(self.camera_matrix[0, 0])

    @property
    def fy(self) -> float:
        return float(self.camera_matrix[1, 1])

    def camera_profile(self, name: str, *, fps: float = 30.0, device: str | int | None = None,
                       description: str = "") -> CameraProfile:
        k = self.camera_matrix
        return CameraProfile(
            name=name,
            description=description or (f"calibrated from {self.views_used} ChArUco views, "
                                        f"RMS reprojection error {self.rms_px:.3f} px"),
            resolution=[int(self.image_size[0]), int(self.image_size[1])],
            fps=float(fps),
            intrinsics=Intrinsics(fx=round(float(k[0, 0]), 4), fy=round(float(k[1, 1]), 4),
                                  cx=round(float(k[0, 2]), 4), cy=round(float(k[1, 2]), 4)),
            distortion=[round(float(x), 8) for x in self.distortion.reshape(-1)],
            device=device,
            calibrated=True,
        )


def calibrate(views: Iterable[BoardView], spec: BoardSpec, *, min_views: int = MIN_VIEWS,
              fix_k3: bool = True, zero_tangent: bool = False) -> Calibration:
    """Intrinsics and distortion from board views (``cv2.calibrateCamera`` on ChArUco corners).

    Raises CaptureError with fewer than ``min_views`` usable views or mixed image sizes.
    """
    board = spec.board()
    obj_pts, img_pts, names = [], [], []
    size: tuple[int, int] | None = None
    for v in views:
        if size is None:
            size = v.image_size
        elif v.image_size != size:
            raise CaptureError(f"{v.name or 'a view'}: image size {v.image_size} differs from {size}; "
                               "calibrate one resolution at a time")
        op, ip = board.matchImagePoints(v.corners_px.reshape(-1, 1, 2), v.ids.reshape(-1, 1))
        if op is None or len(op) < MIN_CORNERS_PER_VIEW:
            continue
        if board.checkCharucoCornersCollinear(v.ids.reshape(-1, 1)):
            continue  # a single row of corners constrains nothing
        obj_pts.append(op.astype(np.float32))
        img_pts.append(ip.astype(np.float32))
        names.append(v.name)
    if size is None or len(obj_pts) < min_views:
        raise CaptureError(f"only {len(obj_pts)} usable board views (need {min_views}): show the whole board, "
                           "tilted differently in each view, filling a good part of the image")
    flags = (cv2.CALIB_FIX_K3 if fix_k3 else 0) | (cv2.CALIB_ZERO_TANGENT_DIST if zero_tangent else 0)
    rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(obj_pts, img_pts, size, None, None, flags=flags)
    per_view = []
    for op, ip, r, t in zip(obj_pts, img_pts, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(op, r, t, k, dist)
        per_view.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - ip.reshape(-1, 2)) ** 2, axis=1)))))
    log.info("calibrated from %d views: fx %.2f fy %.2f cx %.2f cy %.2f, RMS %.3f px",
             len(obj_pts), k[0, 0], k[1, 1], k[0, 2], k[1, 2], rms)
    return Calibration(np.asarray(k, np.float64), np.asarray(dist, np.float64).reshape(-1), size, float(rms),
                       len(obj_pts), tuple(per_view))


LIVE_VIEWS = 15  # distinct board views a live calibration collects


class ViewCollector:
    """Keeps board views that differ from every kept one (mean motion of shared corners >= ``min_change_px``).

    For a live camera: consecutive frames of a board held still add nothing but time.
    """

    def __init__(self, *, max_views: int = 25, min_change_px: float = 20.0) -> None:
        self.max_views = max_views
        self.min_change_px = min_change_px
        self.views: list[BoardView] = []

    @property
    def full(self) -> bool:
        return len(self.views) >= self.max_views

    def offer(self, v: BoardView | None) -> bool:
        """Keep ``v`` if it is new enough; True when kept."""
        if v is None or self.full:
            return False
        for k in self.views:
            common, ia, ib = np.intersect1d(v.ids, k.ids, return_indices=True)
            if len(common) >= MIN_CORNERS_PER_VIEW:
                motion = float(np.mean(np.linalg.norm(v.corners_px[ia] - k.corners_px[ib], axis=1)))
                if motion < self.min_change_px:
                    return False
        self.views.append(v)
        return True


def select_views(views: Iterable[BoardView | None], *, max_views: int = 25,
                 min_change_px: float = 20.0) -> list[BoardView]:
    """The distinct views among ``views`` (see :class:`ViewCollector`), in order."""
    c = ViewCollector(max_views=max_views, min_change_px=min_change_px)
    for v in views:
        c.offer(v)
        if c.full:
            break
    return c.views


def calibrate_from_source(source: CaptureSource, spec: BoardSpec, *, views: int = LIVE_VIEWS, max_frames: int = 900,
                          min_change_px: float = 20.0, min_views: int = MIN_VIEWS,
                          timeout_s: float = 1.0, on_frame: Callable[[Any, BoardView | None, int], None] | None = None
                          ) -> Calibration:
    """Read frames from an opened capture source until ``views`` distinct board views (or ``max_frames``
    frames, or the source ends), then calibrate. The caller owns the source (open/close).
    ``on_frame(frame, detected view or None, views kept so far)`` sees every frame (the live view)."""
    collector = ViewCollector(max_views=views, min_change_px=min_change_px)
    seen = 0
    while seen < max_frames and not collector.full:
        frame = source.read(timeout_s)
        if frame is None:
            if source.state in (SourceState.ENDED, SourceState.FAILED, SourceState.CLOSED):
                break
            continue
        seen += 1
        view = detect_board(frame.image, spec, name=frame.name or f"frame {frame.seq}")
        if collector.offer(view):
            log.info("board view %d of %d (frame %d)", len(collector.views), views, frame.seq)
        if on_frame is not None:
            on_frame(frame, view, len(collector.views))
    log.info("%d distinct board views from %d frames", len(collector.views), seen)
    return calibrate(collector.views, spec, min_views=min_views)


def board_pose(roll_deg: float, pitch_deg: float, yaw_deg: float, center_mm: tuple[float, float, float],
               spec: BoardSpec) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Rotation (3, 3) board -> camera and translation (3,) mm placing the board centre at ``center_mm``.

    Angles turn the board away from facing the camera squarely: pitch about its x axis, roll about its
    y axis, yaw about the optical axis (degrees).
    """
    r, p, y = np.radians([roll_deg, pitch_deg, yaw_deg])
    rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    ry = np.array([[np.cos(r), 0, np.sin(r)], [0, 1, 0], [-np.sin(r), 0, np.cos(r)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    rot = rz @ rx @ ry
    w, h = spec.size_mm
    t = np.asarray(center_mm, np.float64) - rot @ np.array([w / 2, h / 2, 0.0])
    return rot, t


def render_board_view(spec: BoardSpec, camera_matrix: npt.ArrayLike, image_size: tuple[int, int],
                      rotation: npt.ArrayLike, translation_mm: npt.ArrayLike, *,
                      distortion: npt.ArrayLike | None = None, background: int = 110, noise_sigma: float = 0.0,
                      seed: int = 0, board: BoardImage | None = None) -> GrayImage:
    """What a pinhole camera (``camera_matrix``, ``distortion``) sees of the board at the given pose.

    The board plane point (X, Y, 0) mm maps to the ideal image by ``K [r1 r2 t]``; rendering is 2x
    supersampled and area-averaged, then lens distortion is applied by remapping.
    """
    k = np.asarray(camera_matrix, np.float64)
    rot = np.asarray(rotation, np.float64)
    t = np.asarray(translation_mm, np.float64).reshape(3)
    w, h = image_size
    b = board or board_image(spec, px_per_mm=max(4.0, 2.5 * k[0, 0] / max(t[2], 1.0)))
    s = 1.0 / b.px_per_mm
    o = (0.5 - b.margin_px) * s  # board pixel u covers [u - 0.5, u + 0.5]; the board starts at margin - 0.5
    board_px_to_mm = np.array([[s, 0, o], [0, s, o], [0, 0, 1]])
    k2 = np.array([[2 * k[0, 0], 2 * k[0, 1], 2 * k[0, 2] + 0.5], [0, 2 * k[1, 1], 2 * k[1, 2] + 0.5], [0, 0, 1]])
    hom = k2 @ np.column_stack([rot[:, 0], rot[:, 1], t]) @ board_px_to_mm
    big = cv2.warpPerspective(b.image, hom, (2 * w, 2 * h), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=background)
    ideal = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    if distortion is not None and np.any(np.asarray(distortion) != 0):
        mx, my = _distortion_maps(k, np.asarray(distortion, np.float64), (w, h))
        ideal = cv2.remap(ideal, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=background)
    if noise_sigma > 0:
        rng = np.random.default_rng(seed)
        ideal = np.clip(ideal + rng.normal(0.0, noise_sigma, ideal.shape), 0, 255).astype(np.uint8)
    return ideal


_MAPS: dict[bytes, tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]] = {}


def _distortion_maps(k: npt.NDArray[np.float64], dist: npt.NDArray[np.float64],
                     size: tuple[int, int]) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """For each distorted pixel, where it lies in the ideal pinhole image (cached: a few sizes at most)."""
    key = k.tobytes() + dist.tobytes() + struct.pack(">II", *size)
    if key not in _MAPS:
        w, h = size
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pts = np.stack([uu.ravel(), vv.ravel()], axis=1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-9)
        und = cv2.undistortPoints(pts, k, dist, R=None, P=k, criteria=crit).reshape(h, w, 2)
        if len(_MAPS) >= 4:
            _MAPS.pop(next(iter(_MAPS)))
        _MAPS[key] = (und[..., 0].astype(np.float32), und[..., 1].astype(np.float32))
    return _MAPS[key]


def load_images(paths: Iterable[str | os.PathLike[str]]) -> list[tuple[str, npt.NDArray[np.uint8]]]:
    """Images from files and directories (png/jpg/bmp, sorted), read as grayscale (regular files of
    bounded size whose header is checked before decoding: :func:`glovedrv.capture.images.decode_image_file`)."""
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            files += sorted(q for q in p.iterdir() if q.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp"))
        elif p.is_file():
            files.append(p)
        else:
            raise CaptureError(f"{p}: no such image file or directory")
    out = []
    for f in files:
        out.append((str(f), decode_image_file(f, cv2.IMREAD_GRAYSCALE)))  # bounded, header checked first
    if not out:
        raise CaptureError("no board images given (png/jpg files or a directory of them)")
    return out
