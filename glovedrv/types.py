"""Value types that cross module boundaries: frames, front-end features, estimates.

Units are in the field names; arrays document their shape and frame of reference.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from glovedrv.joints import FINGERS, AnglesDeg, angles_to_dict
from glovedrv.pose import WristPose

BGRBuffer = npt.NDArray[np.uint8]  # (h, w, 3) uint8, BGR
MaskBuffer = npt.NDArray[np.uint8]  # (h, w) uint8, 0 or 255


@dataclass(frozen=True)
class Frame:
    """One captured image."""

    image: BGRBuffer
    seq: int  # per-source sequence number, from 0
    timestamp_ns: int  # capture time, time.monotonic_ns() clock (synthetic/video: seq / fps)
    source: str = ""  # e.g. "synthetic:open_to_fist", "camera:0"
    truth: dict[str, Any] | None = None  # ground truth (synthetic source only), the documented ground-truth keys
    name: str = ""  # file name for stored frames


@dataclass(frozen=True)
class MarkerPose:
    """The back-of-hand ArUco marker = the hand frame, in the camera frame."""

    rotation: npt.NDArray[np.float64]  # (3, 3) hand -> camera
    position_mm: npt.NDArray[np.float64]  # (3,) hand-frame origin in the camera frame
    corners_px: npt.NDArray[np.float64]  # (4, 2) OpenCV corner order
    reprojection_error_px: float = 0.0

    @property
    def distance_mm(self) -> float:
        return float(self.position_mm[2])

    def wrist(self) -> WristPose:
        from glovedrv.geometry import rotation_to_rpy_deg

        return WristPose(tuple(float(v) for v in self.position_mm), rotation_to_rpy_deg(self.rotation))  # type: ignore[arg-type]


@dataclass(frozen=True)
class SilhouetteFeatures:
    """docs/method.md §7 and §9 quantities of the hand silhouette.

    ``area_norm`` = pixels x distance_mm^2 (thesis form); ``area_mm2`` = that / (fx fy)
    (camera independent). Likewise the hull perimeter (pixels x distance; / f -> mm).
    ``aspect`` = height / width after the |cos pitch|, |cos roll| correction (eq. 4.3-4.5).
    """

    area_px: float
    area_norm: float
    area_mm2: float
    hull_perimeter_px: float
    perimeter_norm: float
    perimeter_mm: float
    height_px: float  # h1 + h2 (uncorrected)
    width_px: float  # w1 + w2 (uncorrected)
    aspect: float


@dataclass(frozen=True)
class Features:
    """What the front end extracts from one frame."""

    seq: int
    timestamp_ns: int
    image_size: tuple[int, int]  # (width, height)
    marker: MarkerPose | None
    tips_px: npt.NDArray[np.float64]  # (5, 2) pixels, NaN where not visible, FINGERS order
    tip_visible: npt.NDArray[np.bool_]  # (5,)
    silhouette: SilhouetteFeatures | None
    mask: MaskBuffer | None = None  # hand silhouette, if kept
    timings_ms: dict[str, float] = field(default_factory=dict)
    # (k, 2) full-resolution pixels where the hand mask touches the image border (subsampled); None = not
    # computed, empty = the hand is clear of the border (glovedrv.temporal.out_of_view reads it)
    mask_border_px: npt.NDArray[np.float64] | None = None
    # (5,) mm: how far the hand outline reaches past each long finger's base joint along the hand's +y, on the
    # back-of-hand plane (glovedrv.features.outline.finger_reach); NaN thumb / not crossed; None = no marker
    finger_reach_mm: npt.NDArray[np.float64] | None = None


@dataclass(frozen=True)
class FingerState:
    visible: bool  # its tip marker was seen
    source: str  # strategy that produced its angles: ik, table, aspect_table, continuation, shadow, hold,
    # out_of_view (tip outside the image: follows the other fingers or keeps its last answer), none
    confidence: float  # 0..1

    def to_dict(self) -> dict[str, Any]:
        return {"visible": bool(self.visible), "source": self.source, "confidence": round(float(self.confidence), 3)}


@dataclass(frozen=True)
class Estimate:
    """One frame's answer: all 20 angles, the wrist, and per finger how they were obtained."""

    seq: int
    timestamp_ns: int  # capture timestamp of the frame it came from
    hand: str
    angles_deg: AnglesDeg  # (5, 4), always finite and within the profile's limits
    wrist: WristPose | None  # None when no marker was seen
    fingers: dict[str, FingerState]
    hand_present: bool = True  # False = "no hand" (held pose decayed away)
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def t(self) -> float:
        return self.timestamp_ns / 1e9

    def to_json_dict(self, ndigits: int = 3) -> dict[str, Any]:
        """The estimate JSON of docs/conventions.md (one object per frame)."""
        return {
            "t": round(self.t, 6),
            "seq": int(self.seq),
            "hand": self.hand,
            "hand_present": bool(self.hand_present),
            "angles_deg": angles_to_dict(self.angles_deg, ndigits),
            "wrist": self.wrist.to_dict(ndigits) if self.wrist is not None else None,
            "fingers": {f: self.fingers[f].to_dict() for f in FINGERS},
        }
