"""Render options and the result of one synthetic frame."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from glovedrv.types import BGRBuffer, MaskBuffer

Background = Literal["plain", "texture"]


@dataclass(frozen=True)
class RenderOptions:
    """How the synthetic camera renders (all defaults give a clean, noise-free frame).

    - ``seed``: seeds the cluttered background and the sensor noise (noise also
      depends on the frame's ``seq``), so a render is a pure function of
      (profiles, options, pose, seq).
    - ``noise_sigma``: gaussian sensor noise, standard deviation in 8-bit levels.
    - ``blur_px``: gaussian blur sigma in pixels (defocus / motion), 0 = none.
    - ``brightness``: gain applied to the whole frame (1.0 = as lit).
    - ``background``: ``"plain"`` (a smooth wall) or ``"texture"`` (cluttered, seeded).
    - ``scale``: resolution factor against the camera profile (intrinsics scale with it).
    - ``markers`` / ``aruco``: draw the fingertip colour markers / the back-of-hand ArUco marker.
    - ``sleeve``: draw a dark sleeve over the forearm below the palm (not part of the mask).
    - ``light_deg``: image-plane direction toward the light that shades the fingers, degrees
      counter-clockwise from the image's +x axis as seen (``None``: upper left, about 117 deg).
    - ``motion_blur_px`` / ``motion_blur_deg``: length (pixels) and image direction (degrees)
      of a linear motion-blur streak, 0 = none (applied after ``blur_px``, before the noise).
    - ``jpeg_quality``: 1..100 encodes and decodes the finished frame as JPEG at that quality
      (compression artefacts), 0 = none.
    """

    seed: int = 0
    noise_sigma: float = 0.0
    blur_px: float = 0.0
    brightness: float = 1.0
    background: Background = "plain"
    scale: float = 1.0
    markers: bool = True
    aruco: bool = True
    sleeve: bool = False
    light_deg: float | None = None
    motion_blur_px: float = 0.0
    motion_blur_deg: float = 0.0
    jpeg_quality: int = 0

    def __post_init__(self) -> None:
        if self.background not in ("plain", "texture"):
            raise ValueError(f"background must be 'plain' or 'texture', got {self.background!r}")
        for name in ("noise_sigma", "blur_px", "motion_blur_px"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {getattr(self, name)!r}")
        if not np.isfinite(self.brightness) or self.brightness < 0:
            raise ValueError(f"brightness must be a finite number >= 0, got {self.brightness!r}")
        if self.light_deg is not None and not np.isfinite(self.light_deg):
            raise ValueError(f"light_deg must be a finite number or None, got {self.light_deg!r}")
        if not np.isfinite(self.motion_blur_deg):
            raise ValueError(f"motion_blur_deg must be a finite number, got {self.motion_blur_deg!r}")
        if not isinstance(self.jpeg_quality, int) or not 0 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be an integer 0..100 (0 = no JPEG), got {self.jpeg_quality!r}")
        if not np.isfinite(self.scale) or not 0.05 <= self.scale <= 8.0:
            raise ValueError(f"scale must be between 0.05 and 8, got {self.scale!r}")


@dataclass(frozen=True)
class RenderResult:
    """One rendered frame with its ground truth.

    ``image``: (h, w, 3) uint8 BGR. ``mask``: (h, w) uint8 0/255 hand silhouette
    (palm + fingers, markers included). ``truth``: the docs/conventions.md ground-truth
    keys (JSON-ready). The array fields repeat parts of ``truth`` for code:
    ``joints_cam_mm`` (5, 4, 3) camera frame mm (per finger base joint, next two
    joints, tip); ``tips_px`` (5, 2) pixels; ``tip_visible_fraction`` (5,);
    ``marker_corners_px`` (4, 2) OpenCV order; ``angles_deg`` (5, 4) as rendered.
    """

    image: BGRBuffer
    mask: MaskBuffer
    truth: dict[str, Any]
    angles_deg: npt.NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros((5, 4)))
    joints_cam_mm: npt.NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros((5, 4, 3)))
    tips_px: npt.NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros((5, 2)))
    tip_visible_fraction: npt.NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros(5))
    marker_corners_px: npt.NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros((4, 2)))
