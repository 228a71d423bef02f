"""The default front end: frame -> :class:`~glovedrv.types.Features`.

Stages, each a replaceable object (pass your own to :class:`FrontEnd`)::

    denoise    Denoiser(image) -> Prepared           (glovedrv.features.denoise)
    marker     MarkerDetector.detect(gray, prev)     (glovedrv.features.aruco)
    tips       TipDetector.detect(prep, marker, prev)(glovedrv.features.tips)
    silhouette Segmenter(...) + silhouette_features  (glovedrv.features.silhouette)

Settings come from a mapping (``ComponentContext.settings["frontend"]``), flat dotted keys or
nested: ``{"denoise.scale": 2, "segmentation": {"mode": "both"}}``; docs/frontend.md lists them.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.errors import CaptureError, UsageError
from glovedrv.features.aruco import MarkerDetector, MarkerSettings, camera_matrix
from glovedrv.features.denoise import Denoiser, DenoiseSettings, Prepared
from glovedrv.features.silhouette import SegmentationSettings, Segmenter, silhouette_features
from glovedrv.features.tips import TipDetector, TipSettings
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.types import Features, Frame, MarkerPose, MaskBuffer

log = logging.getLogger(__name__)

_K3 = np.ones((3, 3), np.uint8)

_GROUPS: dict[str, type] = {
    "denoise": DenoiseSettings,
    "marker": MarkerSettings,
    "tips": TipSettings,
    "segmentation": SegmentationSettings,
}


@dataclass(frozen=True)
class FrontEndSettings:
    denoise: DenoiseSettings = field(default_factory=DenoiseSettings)
    marker: MarkerSettings = field(default_factory=MarkerSettings)
    tips: TipSettings = field(default_factory=TipSettings)
    segmentation: SegmentationSettings = field(default_factory=SegmentationSettings)
    keep_mask: bool = True  # Features.mask = the silhouette at the processing resolution
    marker_fill: float = 1.45  # marker quad (grown by this about its centre, for the white border) counts as hand
    tip_hold_frames: int = 5  # remember a lost tip's last position this long for blob tracking
    background_image: str | None = None  # BGR image of the empty scene (segmentation.mode background/both)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None) -> FrontEndSettings:
        """Build from ``{"denoise.scale": 1}`` or ``{"denoise": {"scale": 1}}``; unknown keys are UsageErrors."""
        if not data:
            return cls()
        if isinstance(data, FrontEndSettings):
            return data
        groups: dict[str, dict[str, Any]] = {g: {} for g in _GROUPS}
        top: dict[str, Any] = {}
        for key, value in data.items():
            head, _, rest = str(key).partition(".")
            if head in _GROUPS and rest:
                groups[head][rest] = value
            elif head in _GROUPS and isinstance(value, Mapping):
                groups[head].update(value)
            else:
                top[key] = value
        names = {f.name for f in dataclasses.fields(cls)} - set(_GROUPS)
        for key in top:
            if key not in names:
                raise UsageError(f"front end setting {key!r} is unknown (see docs/frontend.md)")
        built: dict[str, Any] = dict(top)
        for g, kind in _GROUPS.items():
            known = {f.name for f in dataclasses.fields(kind)}
            for key in groups[g]:
                if key not in known:
                    raise UsageError(f"front end setting {g}.{key!r} is unknown (known: {', '.join(sorted(known))})")
            try:
                built[g] = kind(**groups[g])
            except TypeError as e:
                raise UsageError(f"front end settings {g}: {e}") from None
        return cls(**built)


class FrontEnd:
    """interfaces.FeatureExtractor: marker pose, visible tips and silhouette features of one frame."""

    name = "default"

    def __init__(self, hand: HandProfile, camera: CameraProfile, settings: FrontEndSettings | Mapping[str, Any] |
                 None = None, *, denoiser: Denoiser | None = None, marker: MarkerDetector | None = None,
                 tips: TipDetector | None = None, segmenter: Segmenter | None = None) -> None:
        self.settings = settings if isinstance(settings, FrontEndSettings) else FrontEndSettings.from_mapping(settings)
        s = self.settings
        self.hand, self.camera = hand, camera
        self.denoiser = denoiser or Denoiser(s.denoise)
        self.marker_detector = marker or MarkerDetector(hand, camera, s.marker)
        self.tip_detector = tips or TipDetector(hand, camera, s.tips)
        self.segmenter = segmenter or Segmenter(hand.skin.color_bgr, s.segmentation)
        self.marker_center_mm = np.asarray(hand.markers.aruco.center_mm, dtype=np.float64)
        self._prev_marker: MarkerPose | None = None
        self._prev_tips = np.full((5, 2), np.nan)
        self._lost_for = np.zeros(5, dtype=int)
        if s.background_image:
            img = cv2.imread(str(Path(s.background_image).expanduser()), cv2.IMREAD_COLOR)
            if img is None:
                raise UsageError(f"front end setting background_image: cannot read {s.background_image!r} "
                                 "(give a PNG/JPEG of the empty scene)")
            self.learn_background(img)

    def reset(self) -> None:
        """Forget tracking state (the next frame searches the full image)."""
        self._prev_marker = None
        self._prev_tips[:] = np.nan
        self._lost_for[:] = 0

    def learn_background(self, image: npt.NDArray[np.uint8]) -> None:
        """Use ``image`` (the scene without the hand, full resolution BGR) for background subtraction."""
        self._check(image, "background image")
        self.segmenter.set_background(self.denoiser(image).small)

    def _check(self, image: Any, what: str) -> None:
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            desc = f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
            raise CaptureError(f"{what}: expected an (h, w, 3) uint8 BGR image, got {desc}")
        h, w = image.shape[:2]
        if w * self.camera.height != h * self.camera.width:
            raise CaptureError(f"{what}: frame is {w}x{h} but camera profile {self.camera.name!r} is "
                               f"{self.camera.width}x{self.camera.height} (use a camera profile of this aspect)")

    def extract(self, frame: Frame) -> Features:
        t0 = time.perf_counter()
        image = frame.image
        self._check(image, f"frame {frame.seq} from {frame.source or 'source'}")
        prep = self.denoiser(image)
        t1 = time.perf_counter()
        marker = self.marker_detector.detect(prep.gray, self._prev_marker)
        t2 = time.perf_counter()
        raw = self.segmenter.raw_mask(prep.small, prep.hsv)
        tips = self.tip_detector.detect(prep, marker, self._prev_tips, raw)
        t3 = time.perf_counter()
        mask, sil = self._silhouette(prep, marker, raw, tips.blobs)
        t4 = time.perf_counter()
        self._prev_marker = marker
        self._update_tracks(tips.tips_px, tips.visible)
        h, w = image.shape[:2]
        return Features(
            seq=frame.seq, timestamp_ns=frame.timestamp_ns, image_size=(w, h), marker=marker,
            tips_px=tips.tips_px, tip_visible=tips.visible, silhouette=sil,
            mask=mask if self.settings.keep_mask else None,
            timings_ms={"denoise": (t1 - t0) * 1e3, "marker": (t2 - t1) * 1e3, "tips": (t3 - t2) * 1e3,
                        "silhouette": (t4 - t3) * 1e3, "total": (t4 - t0) * 1e3},
        )

    def _update_tracks(self, tips: npt.NDArray[np.float64], vis: npt.NDArray[np.bool_]) -> None:
        self._lost_for = np.where(vis, 0, self._lost_for + 1)
        self._prev_tips[vis] = tips[vis]
        self._prev_tips[self._lost_for > self.settings.tip_hold_frames] = np.nan

    def _silhouette(self, prep: Prepared, marker: MarkerPose | None, raw: MaskBuffer, blobs: MaskBuffer):
        # marker/skin mixed pixels at a tip's rim have a hue between both ranges: grow the tip
        # pixels by one so skin and marker join (the boundary is re-decided by refine_edges)
        extra = cv2.dilate(blobs, _K3)
        seed = None
        if marker is not None:
            c = marker.corners_px
            mid = c.mean(axis=0)
            quad = prep.to_small(mid + (c - mid) * self.settings.marker_fill)
            extra = extra.copy()
            cv2.fillConvexPoly(extra, np.round(quad * 16).astype(np.int32), 255, cv2.LINE_8, 4)
            seed = tuple(prep.to_small(mid))
        mask = self.segmenter.finish(raw, prep.small, extra, seed)
        if marker is None:
            return mask, None
        k = camera_matrix(self.camera, prep.full.shape[1])
        s = prep.scale
        sil = silhouette_features(mask, marker.rotation, marker.position_mm, self.marker_center_mm,
                                  k[0, 0] / s, k[1, 1] / s, (k[0, 2] - (s - 1) / 2) / s, (k[1, 2] - (s - 1) / 2) / s,
                                  pixel_scale=s)
        return mask, sil
