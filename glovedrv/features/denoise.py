"""Noise removal and the shared image pyramid every later stage reads.

The thesis removed noise on a 320x240 downscale of the 640x480 frame (docs/method.md §10).
Here the downscale itself is the main filter: ``INTER_AREA`` averages ``scale x scale``
pixels, dividing independent sensor noise by ``scale``; an optional median filter on the
small image removes impulse noise. Colour classification (skin, tip markers) runs on the
small image; the stages that need full-resolution precision (ArUco corners, tip centroids)
read the full frame only around what they found.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.errors import UsageError
from glovedrv.types import BGRBuffer

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DenoiseSettings:
    scale: int = 2  # processing-resolution divisor (1 = full resolution)
    median_ksize: int = 0  # median filter on the small image (0 = off, else 3 or 5)

    def __post_init__(self) -> None:
        if self.scale not in (1, 2, 4):
            raise UsageError(f"front end setting denoise.scale={self.scale}: use 1, 2 or 4")
        if self.median_ksize not in (0, 3, 5):
            raise UsageError(f"front end setting denoise.median_ksize={self.median_ksize}: use 0, 3 or 5")


Roi = tuple[int, int, int, int]  # x0, y0, x1, y1 (exclusive) at the processing resolution


@dataclass(frozen=True)
class Prepared:
    """One frame at full and processing resolution.

    ``small`` pixel ``j`` covers full pixels ``scale*j .. scale*j + scale-1``, so a small-image
    coordinate ``q`` is the full-image coordinate ``scale*q + (scale-1)/2``.

    ``roi`` (processing-resolution ``x0, y0, x1, y1``): when set, ``small`` and ``hsv`` hold the
    frame only inside it (zeros elsewhere) -- the front end tracks the hand and leaves the rest
    of the frame alone. ``gray`` (full-resolution grey, for ArUco) is converted when first read;
    :meth:`gray_region` converts only a rectangle when the whole has not been needed.
    """

    full: BGRBuffer  # (H, W, 3) as captured
    small: BGRBuffer  # (H/scale, W/scale, 3) denoised
    hsv: npt.NDArray[np.uint8]  # (H/scale, W/scale, 3) HSV of ``small`` (H 0..179)
    scale: int
    roi: Roi | None = None

    @cached_property
    def gray(self) -> npt.NDArray[np.uint8]:
        """(H, W) full-resolution grey."""
        return cv2.cvtColor(self.full, cv2.COLOR_BGR2GRAY)

    def gray_region(self, x0: int, y0: int, x1: int, y1: int) -> npt.NDArray[np.uint8]:
        """Full-resolution grey of ``full[y0:y1, x0:x1]`` (a view of :attr:`gray` once that exists)."""
        if "gray" in self.__dict__:
            return self.gray[y0:y1, x0:x1]
        return cv2.cvtColor(self.full[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY)

    @property
    def small_shape(self) -> tuple[int, int]:
        return self.small.shape[0], self.small.shape[1]

    def to_full(self, q: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Small-image pixel coordinates -> full-image pixel coordinates."""
        return np.asarray(q, dtype=np.float64) * self.scale + (self.scale - 1) / 2.0

    def to_small(self, p: npt.ArrayLike) -> npt.NDArray[np.float64]:
        return (np.asarray(p, dtype=np.float64) - (self.scale - 1) / 2.0) / self.scale


class RoiCanvas:
    """A reusable zero-filled buffer for ROI results: :meth:`take` clears only what the last user wrote
    (the previous ROI) instead of allocating and zeroing a whole frame (~0.1 ms and ~0.5 MB of cache
    traffic per tracked frame). The array it returns is valid until the next :meth:`take`."""

    def __init__(self) -> None:
        self._buf: npt.NDArray[np.uint8] | None = None
        self._dirty: Roi | None = None

    def take(self, shape: tuple[int, ...], roi: Roi) -> npt.NDArray[np.uint8]:
        """The buffer (``shape``, uint8), zero everywhere but possibly inside ``roi`` (the caller fills it)."""
        buf = self._buf
        if buf is None or buf.shape != tuple(shape):
            buf = self._buf = np.zeros(shape, np.uint8)
        elif self._dirty is not None:
            x0, y0, x1, y1 = self._dirty
            buf[y0:y1, x0:x1] = 0
        self._dirty = roi
        return buf


class Denoiser:
    """Replaceable first stage: ``Denoiser(settings)(image, roi=None) -> Prepared``.

    ``reuse_buffers=True`` (what :class:`~glovedrv.features.frontend.FrontEnd` uses): an ROI call's
    ``small`` and ``hsv`` live in buffers the next ROI call overwrites -- use one Prepared at a time.
    """

    def __init__(self, settings: DenoiseSettings | None = None, *, reuse_buffers: bool = False) -> None:
        self.settings = settings or DenoiseSettings()
        self.reuse_buffers = bool(reuse_buffers)
        self._canvas = (RoiCanvas(), RoiCanvas())

    def __call__(self, image: BGRBuffer, roi: Roi | None = None) -> Prepared:
        """``roi`` (processing-resolution rectangle): denoise and convert only that part of the frame.

        Inside the ROI the result equals the whole-frame result (``INTER_AREA`` at an integer
        scale averages aligned blocks; with a median filter the ROI's outer ``ksize // 2`` pixels
        see the ROI's border instead of their neighbours, which a tracking margin absorbs).
        """
        s = self.settings
        h, w = image.shape[:2]
        sh, sw = h // s.scale, w // s.scale
        if roi is not None and (h % s.scale or w % s.scale):
            roi = None  # a non-integer resize ratio: blocks would not align
        if roi is not None:
            x0, y0, x1, y1 = max(0, roi[0]), max(0, roi[1]), min(sw, roi[2]), min(sh, roi[3])
            if x0 <= 0 and y0 <= 0 and x1 >= sw and y1 >= sh:
                roi = None
            elif x1 - x0 < 2 or y1 - y0 < 2:
                roi = None
            else:
                roi = (x0, y0, x1, y1)
        if roi is None:
            small = self._small(image, sw, sh)
            return Prepared(image, small, cv2.cvtColor(small, cv2.COLOR_BGR2HSV), s.scale)
        x0, y0, x1, y1 = roi
        k = s.scale
        part = self._small(image[y0 * k:y1 * k, x0 * k:x1 * k], x1 - x0, y1 - y0)
        if self.reuse_buffers:
            small, hsv = self._canvas[0].take((sh, sw, 3), roi), self._canvas[1].take((sh, sw, 3), roi)
        else:
            small, hsv = np.zeros((sh, sw, 3), np.uint8), np.zeros((sh, sw, 3), np.uint8)
        small[y0:y1, x0:x1] = part
        cv2.cvtColor(part, cv2.COLOR_BGR2HSV, dst=hsv[y0:y1, x0:x1])
        return Prepared(image, small, hsv, s.scale, roi)

    def _small(self, image: BGRBuffer, sw: int, sh: int) -> BGRBuffer:
        s = self.settings
        if s.scale == 1:
            small = image
        else:
            small = cv2.resize(image, (sw, sh), interpolation=cv2.INTER_AREA)
        if s.median_ksize:
            small = cv2.medianBlur(small, s.median_ksize)
        return small
