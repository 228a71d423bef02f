"""Noise removal and the shared image pyramid every later stage reads.

The thesis removed noise on a 320x240 downscale of the 640x480 frame (METHOD.md §10).
Here the downscale itself is the main filter: ``INTER_AREA`` averages ``scale x scale``
pixels, dividing independent sensor noise by ``scale``; an optional median filter on the
small image removes impulse noise. Colour classification (skin, tip markers) runs on the
small image; the stages that need full-resolution precision (ArUco corners, tip centroids)
read the full frame only around what they found.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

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


@dataclass(frozen=True)
class Prepared:
    """One frame at full and processing resolution.

    ``small`` pixel ``j`` covers full pixels ``scale*j .. scale*j + scale-1``, so a small-image
    coordinate ``q`` is the full-image coordinate ``scale*q + (scale-1)/2``.
    """

    full: BGRBuffer  # (H, W, 3) as captured
    gray: npt.NDArray[np.uint8]  # (H, W) full-resolution grey (ArUco)
    small: BGRBuffer  # (H/scale, W/scale, 3) denoised
    hsv: npt.NDArray[np.uint8]  # (H/scale, W/scale, 3) HSV of ``small`` (H 0..179)
    scale: int

    def to_full(self, q: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Small-image pixel coordinates -> full-image pixel coordinates."""
        return np.asarray(q, dtype=np.float64) * self.scale + (self.scale - 1) / 2.0

    def to_small(self, p: npt.ArrayLike) -> npt.NDArray[np.float64]:
        return (np.asarray(p, dtype=np.float64) - (self.scale - 1) / 2.0) / self.scale


class Denoiser:
    """Replaceable first stage: ``Denoiser(settings)(image) -> Prepared``."""

    def __init__(self, settings: DenoiseSettings | None = None) -> None:
        self.settings = settings or DenoiseSettings()

    def __call__(self, image: BGRBuffer) -> Prepared:
        s = self.settings
        h, w = image.shape[:2]
        if s.scale == 1:
            small = image
        else:
            small = cv2.resize(image, (w // s.scale, h // s.scale), interpolation=cv2.INTER_AREA)
        if s.median_ksize:
            small = cv2.medianBlur(small, s.median_ksize)
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
        return Prepared(image, gray, small, hsv, s.scale)
