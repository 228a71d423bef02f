"""Capture source: a folder of still images (PNG/JPEG/BMP), in natural sort order.

``images:DIR`` plays every image in ``DIR`` once (``images:FILE`` plays one). Unreadable
images and images of the wrong size are skipped, counted (``skipped``) and logged; the
source never raises mid-stream.

Every image is read with :func:`read_image`: at most :data:`MAX_IMAGE_BYTES` from a regular file,
and the size its PNG / JPEG / BMP header claims is checked *before* decoding (OpenCV allocates
whatever a header claims, so a 1 MB file can ask for gigabytes), against the camera profile's
resolution when there is one. If the folder holds the renderer's ground truth
(``truth.jsonl``, one object per frame with a ``frame`` key), each frame carries its truth.
"""

from __future__ import annotations

import json
import logging
import re
import struct
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glovedrv.bounded import read_bounded
from glovedrv.errors import CaptureError
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.interfaces import SourceState
from glovedrv.profile.models import MAX_RESOLUTION_PX, CameraProfile
from glovedrv.types import Frame

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
TRUTH_FILES = ("truth.jsonl", "truth.json")
MAX_IMAGE_BYTES = 64 * 1024 * 1024
MAX_TRUTH_BYTES = 64 * 1024 * 1024
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def header_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) as a PNG, JPEG or BMP header states it, or None when ``data`` is none of those
    (or its header is cut short)."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24 and data[12:16] == b"IHDR":
        w, h = struct.unpack(">II", data[16:24])
        return int(w), int(h)
    if data[:2] == b"BM" and len(data) >= 26:
        w, h = struct.unpack("<ii", data[18:26])
        return abs(int(w)), abs(int(h))  # a negative height is a top-down bitmap
    if data[:2] == b"\xff\xd8":
        i = 2
        while i + 4 <= len(data):
            if data[i] != 0xFF:
                return None
            marker = data[i + 1]
            if marker == 0xFF:  # fill byte
                i += 1
                continue
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # no length
                i += 2
                continue
            (length,) = struct.unpack(">H", data[i + 2:i + 4])
            if marker in _JPEG_SOF:
                if i + 9 > len(data):
                    return None
                h, w = struct.unpack(">HH", data[i + 5:i + 9])
                return int(w), int(h)
            if marker == 0xDA or length < 2:  # image data before any frame header
                return None
            i += 2 + length
    return None


def read_image(path: str | Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """Decode the image file ``path`` as 8-bit BGR; CaptureError (naming the file) when it is not a readable
    PNG / JPEG / BMP of at most :data:`MAX_IMAGE_BYTES`, when its header claims more than
    MAX_RESOLUTION_PX pixels a side, or -- ``size`` = the expected (width, height) -- another size.
    The header is checked before anything is decoded."""
    img = decode_image_file(path, cv2.IMREAD_COLOR, size)
    problem = frame_problem(img, size)
    if problem:
        raise CaptureError(f"{path}: {problem}")
    return img


def decode_image_file(path: str | Path, flags: int, size: tuple[int, int] | None = None) -> np.ndarray:
    """``cv2.imdecode(..., flags)`` of the image file ``path`` (``cv2.IMREAD_COLOR`` / ``IMREAD_GRAYSCALE``),
    read through :func:`glovedrv.bounded.read_bounded`: a regular file of at most :data:`MAX_IMAGE_BYTES`
    whose PNG / JPEG / BMP header claims at most MAX_RESOLUTION_PX a side (and ``size`` when given),
    checked before decoding. CaptureError naming the file otherwise."""
    p = Path(path)
    data = read_bounded(p, MAX_IMAGE_BYTES, lambda msg: CaptureError(f"{p}: {msg}"))
    claimed = header_size(data)
    if claimed is None:
        raise CaptureError(f"{p}: not a PNG, JPEG or BMP image (or its header is cut short)")
    w, h = claimed
    if not (0 < w <= MAX_RESOLUTION_PX and 0 < h <= MAX_RESOLUTION_PX):
        raise CaptureError(f"{p}: its header claims {w}x{h} pixels; at most {MAX_RESOLUTION_PX} a side are read")
    if size is not None and (w, h) != tuple(size):
        raise CaptureError(f"{p}: frame is {w}x{h}, the camera profile expects {size[0]}x{size[1]} "
                           "(use the camera profile the images were taken with)")
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    except cv2.error as e:
        raise CaptureError(f"{p}: cannot be decoded ({str(e).strip().splitlines()[-1]})") from None
    if img is None:
        raise CaptureError(f"{p}: cannot be decoded")
    return img


def frame_problem(image: Any, size: tuple[int, int] | None) -> str | None:
    """Why ``image`` is not a usable frame (``size`` = expected (width, height)), or None."""
    if not isinstance(image, np.ndarray):
        return f"not an image ({type(image).__name__})"
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        return f"expected 8-bit 3-channel BGR, got {image.dtype} with shape {image.shape}"
    if size is not None and (image.shape[1], image.shape[0]) != tuple(size):
        return f"frame is {image.shape[1]}x{image.shape[0]}, the camera profile expects {size[0]}x{size[1]}"
    return None


def natural_key(name: str) -> list[Any]:
    """``frame_2.png`` before ``frame_10.png``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


BY_PRODUCT_SUFFIXES = (".mask.png", ".overlay.png")  # written beside frames by render / estimate --overlay


def list_images(path: Path) -> list[Path]:
    """The frames in a folder, in natural order; silhouette masks and overlays beside them are not frames."""
    return sorted((p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
                   and not p.name.lower().endswith(BY_PRODUCT_SUFFIXES)), key=lambda p: natural_key(p.name))


def load_truth(folder: Path) -> dict[str, dict[str, Any]]:
    """``{frame file name: truth}`` from a truth.jsonl beside the images (empty if none or unreadable)."""
    for name in TRUTH_FILES:
        p = folder / name
        if not p.is_file():
            continue
        out: dict[str, dict[str, Any]] = {}
        try:
            text = read_bounded(p, MAX_TRUTH_BYTES, lambda msg: ValueError(msg)).decode("utf-8")
            for line in text.splitlines():
                line = line.strip()
                if line:
                    obj = json.loads(line)
                    if isinstance(obj, dict) and "frame" in obj:
                        out[str(obj["frame"])] = obj
        except (OSError, ValueError) as e:
            log.warning("%s: ignoring ground truth (%s)", p, e)
            return {}
        return out
    return {}


class ImageFolderSource:
    """interfaces.CaptureSource over still images; timestamps are ``index / fps`` (camera profile fps)."""

    def __init__(self, path: str | Path, camera: CameraProfile | None = None, *, fps: float | None = None,
                 loop: bool = False) -> None:
        self.path = Path(path).expanduser()
        self.name = f"images:{path}"
        self.camera = camera
        self.fps = float(fps or (camera.fps if camera is not None else 30.0))
        self.loop = loop
        self.skipped = 0  # unreadable or wrong-size images
        self._files: list[Path] = []
        self._truth: dict[str, dict[str, Any]] = {}
        self._i = 0
        self._seq = 0
        self._pass_delivered = 0
        self._visited = 0
        self._state = SourceState.CLOSED

    @property
    def state(self) -> SourceState:
        return self._state

    @property
    def files(self) -> list[Path]:
        return list(self._files)

    def open(self) -> None:
        self._state = SourceState.OPENING
        p = self.path
        if not p.exists():
            self._state = SourceState.FAILED
            raise CaptureError(f"images {p}: no such file or directory")
        if p.is_dir():
            self._files = list_images(p)
            if not self._files:
                self._state = SourceState.FAILED
                raise CaptureError(f"images {p}: no {'/'.join(s[1:] for s in IMAGE_SUFFIXES)} files in this folder")
            self._truth = load_truth(p)
        elif p.suffix.lower() in IMAGE_SUFFIXES:
            self._files = [p]
            self._truth = load_truth(p.parent)
        else:
            self._state = SourceState.FAILED
            raise CaptureError(f"images {p}: not an image file ({', '.join(IMAGE_SUFFIXES)}) or folder")
        self._i = 0
        self._seq = 0
        self._pass_delivered = 0
        self._visited = 0
        self._state = SourceState.STREAMING
        log.info("%s: %d images", self.name, len(self._files))

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        if self._state is not SourceState.STREAMING:
            return None
        size = (self.camera.width, self.camera.height) if self.camera is not None else None
        while True:
            if self._i >= len(self._files):
                if not self.loop or self._pass_delivered == 0:  # a loop with no readable image ends too
                    self._state = SourceState.ENDED
                    return None
                self._i = 0
                self._pass_delivered = 0
            f = self._files[self._i]
            self._i += 1
            idx = self._visited  # files visited so far (skipped ones and loops too): the timestamp clock
            self._visited += 1
            try:
                img = read_image(f, size)
            except CaptureError as e:
                self.skipped += 1
                log.warning("%s: skipping %s", self.name, e)
                continue
            frame = Frame(image=img, seq=self._seq, timestamp_ns=int(round(idx * 1e9 / self.fps)), source=self.name,
                          truth=self._truth.get(f.name), name=f.name)
            self._seq += 1
            self._pass_delivered += 1
            return frame

    def close(self) -> None:
        self._state = SourceState.CLOSED

    def __enter__(self) -> ImageFolderSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def images_factory(spec: str, ctx: Any) -> ImageFolderSource:
    """SourceFactory for ``--source images:DIR`` (or ``images:FILE``): stills in natural sort order."""
    from glovedrv.errors import UsageError

    if not spec:
        raise UsageError("--source images needs a folder: images:DIR")
    return ImageFolderSource(spec, ctx.camera, loop=ctx.settings.loop)


@hookimpl
def glovedrv_register_sources(register: Register) -> None:
    """Built-in plugin: ``--source images:DIR``."""
    register("images", images_factory)
