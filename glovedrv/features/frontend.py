"""The default front end: frame -> :class:`~glovedrv.types.Features`.

Stages, each a replaceable object (pass your own to :class:`FrontEnd`)::

    denoise    Denoiser(image) -> Prepared           (glovedrv.features.denoise)
    marker     MarkerDetector.detect(gray, prev)     (glovedrv.features.aruco)
    tips       TipDetector.detect(prep, marker, prev)(glovedrv.features.tips)
    silhouette Segmenter(...) + silhouette_features  (glovedrv.features.silhouette)

Settings come from a mapping (the ``frontend`` setting, :class:`glovedrv.settings.Settings`), flat dotted keys or
nested: ``{"denoise.scale": 2, "segmentation": {"mode": "both"}}``; docs/frontend.md lists them.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.capture.images import read_image
from glovedrv.errors import CaptureError, UsageError
from glovedrv.features.aruco import MarkerDetector, MarkerSettings, camera_matrix
from glovedrv.features.denoise import Denoiser, DenoiseSettings, Prepared, Roi, RoiCanvas
from glovedrv.features.outline import FingerSectors, border_contact, finger_reach
from glovedrv.features.silhouette import SegmentationSettings, Segmenter, silhouette_features
from glovedrv.features.tips import TipDetector, TipSettings
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.types import Features, Frame, MarkerPose, MaskBuffer, SilhouetteFeatures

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
    track: bool = True  # after a frame with the marker, process only the hand's region (ROI) of the next frame
    track_margin: float = 0.10  # ROI = last hand box, led by its last step, grown by this x its larger side ...
    track_min_px: int = 16  # ... and at least this many processing pixels
    track_refresh_frames: int = 0  # a whole frame after this many tracked ones in a row (0: only when needed)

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


class _Hand(NamedTuple):
    """One frame's hand mask: the whole frame's and the part that was cleaned up (the ROI, or the whole)."""

    mask: MaskBuffer  # (h, w) processing resolution, the whole frame
    part: MaskBuffer  # the cleaned-up part of it (a view of the ROI, or ``mask`` itself)
    offset: tuple[int, int]  # processing pixel of ``part``'s (0, 0)
    bbox: tuple[int, int, int, int]  # x, y, w, h of the hand pixels in ``mask`` (zeros when none)
    features: SilhouetteFeatures | None


class FrontEnd:
    """interfaces.FeatureExtractor: marker pose, visible tips and silhouette features of one frame."""

    name = "default"

    def __init__(self, hand: HandProfile, camera: CameraProfile, settings: FrontEndSettings | Mapping[str, Any] |
                 None = None, *, denoiser: Denoiser | None = None, marker: MarkerDetector | None = None,
                 tips: TipDetector | None = None, segmenter: Segmenter | None = None) -> None:
        self.settings = settings if isinstance(settings, FrontEndSettings) else FrontEndSettings.from_mapping(settings)
        s = self.settings
        self.hand, self.camera = hand, camera
        self.denoiser = denoiser or Denoiser(s.denoise, reuse_buffers=True)  # one Prepared per frame
        self.marker_detector = marker or MarkerDetector(hand, camera, s.marker)
        self.tip_detector = tips or TipDetector(hand, camera, s.tips)
        self.segmenter = segmenter or Segmenter(hand.skin.color_bgr, s.segmentation)
        self.marker_center_mm = np.asarray(hand.markers.aruco.center_mm, dtype=np.float64)
        self.sectors = FingerSectors.from_profile(hand)
        self._prev_marker: MarkerPose | None = None
        self._prev_tips = np.full((5, 2), np.nan)
        self._lost_for = np.zeros(5, dtype=int)
        # tracking: the hand's box (processing resolution) in the last frame, None = search the whole frame
        self._hand_box: Roi | None = None
        self._prev_box: Roi | None = None  # the box before that (the ROI leads a moving hand by its last step)
        self._can_track = isinstance(self.denoiser, Denoiser) and isinstance(self.segmenter, Segmenter)
        self.last_roi: Roi | None = None  # the ROI the last frame was processed in (None = whole frame)
        self.roi_fallbacks = 0  # frames redone on the whole frame because the hand reached the ROI's edge
        self._tracked_run = 0  # tracked frames since the last whole one
        self._raw_canvas, self._blob_canvas = RoiCanvas(), RoiCanvas()  # tracked frames' raw / blob masks
        self._k_cache: tuple[int, npt.NDArray[np.float64]] | None = None  # (frame width, camera matrix)
        self._quad_memo: tuple[MarkerPose, int, npt.NDArray[np.float64]] | None = None  # this frame's marker quad
        if s.background_image:
            try:  # bounded read, header checked before decoding
                img = read_image(Path(s.background_image).expanduser())
            except CaptureError as e:
                raise UsageError(f"front end setting background_image: {e} (give a PNG/JPEG of the empty "
                                 "scene)") from None
            self.learn_background(img)

    def reset(self) -> None:
        """Forget tracking state (the next frame searches the full image)."""
        self._prev_marker = None
        self._prev_tips[:] = np.nan
        self._lost_for[:] = 0
        self._hand_box = None
        self._prev_box = None
        self._tracked_run = 0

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
        roi = self._track_roi(image.shape) if self._hand_box is not None and not self._refresh_due() else None
        prep = self.denoiser(image, roi) if roi is not None else self.denoiser(image)
        t1 = time.perf_counter()
        marker = self._detect_marker(prep)
        t2 = time.perf_counter()
        if prep.roi is not None and (marker is None or not self._quad_inside(prep, marker)):
            prep = self.denoiser(image)  # lost (the marker stage searched the whole frame) or leaving the ROI
        tips, hand, t3 = self._rest(prep, marker)
        if prep.roi is not None and self._reaches_roi_edge(hand.bbox, hand.mask.shape, prep.roi):
            self.roi_fallbacks += 1  # the hand grew or moved past the margin: the whole frame, as untracked
            prep = self.denoiser(image)
            tips, hand, _ = self._rest(prep, marker)
        mask = hand.mask
        reach = self._reach(prep, marker, hand)
        t4 = time.perf_counter()
        self.last_roi = prep.roi
        self._tracked_run = self._tracked_run + 1 if prep.roi is not None else 0
        self._prev_marker = marker
        track = self.settings.track and self._can_track
        box = self._box(prep, marker, hand.bbox, mask.shape, tips.tips_px[tips.visible]) if track else None
        self._prev_box = self._hand_box if box is not None else None
        self._hand_box = box
        self._update_tracks(tips.tips_px, tips.visible)
        h, w = image.shape[:2]
        return Features(
            seq=frame.seq, timestamp_ns=frame.timestamp_ns, image_size=(w, h), marker=marker,
            tips_px=tips.tips_px, tip_visible=tips.visible, silhouette=hand.features,
            mask=mask if self.settings.keep_mask else None, mask_border_px=self._border(mask, hand.bbox, prep.scale),
            finger_reach_mm=reach,
            timings_ms={"denoise": (t1 - t0) * 1e3, "marker": (t2 - t1) * 1e3, "tips": (t3 - t2) * 1e3,
                        "silhouette": (t4 - t3) * 1e3, "total": (t4 - t0) * 1e3},
        )

    @staticmethod
    def _border(mask: MaskBuffer, bbox: tuple[int, int, int, int], scale: int) -> npt.NDArray[np.float64]:
        """:func:`border_contact` of the mask; with the hand's box clear of the image edges, nothing to look at."""
        x, y, bw, bh = bbox
        h, w = mask.shape[:2]
        if bw and bh and x > 0 and y > 0 and x + bw < w and y + bh < h:
            return np.empty((0, 2))
        return border_contact(mask, scale)

    def _intrinsics(self, prep: Prepared, x0: int = 0, y0: int = 0) -> tuple[float, float, float, float]:
        """fx, fy, cx, cy at the processing resolution, for a mask whose pixel (0, 0) is processing pixel (x0, y0)."""
        width = prep.full.shape[1]
        if self._k_cache is None or self._k_cache[0] != width:
            self._k_cache = (width, camera_matrix(self.camera, width))
        k = self._k_cache[1]
        s = prep.scale
        return (float(k[0, 0] / s), float(k[1, 1] / s), float((k[0, 2] - (s - 1) / 2) / s - x0),
                float((k[1, 2] - (s - 1) / 2) / s - y0))

    def _reach(self, prep: Prepared, marker: MarkerPose | None, hand: _Hand) -> npt.NDArray[np.float64] | None:
        if marker is None:
            return None
        # the mask is zero outside the part that was cleaned up: the part's outline is the whole mask's
        x0, y0 = hand.offset
        fx, fy, cx, cy = self._intrinsics(prep, x0, y0)
        return finger_reach(hand.part, self.sectors, marker.rotation, marker.position_mm, fx, fy, cx, cy)

    def _detect_marker(self, prep: Prepared) -> MarkerPose | None:
        if isinstance(self.marker_detector, MarkerDetector):
            return self.marker_detector.detect(prep, self._prev_marker)  # converts only what it searches
        return self.marker_detector.detect(prep.gray, self._prev_marker)

    def _rest(self, prep: Prepared, marker: MarkerPose | None) -> tuple[Any, _Hand, float]:
        if prep.roi is not None:
            shape = prep.small_shape
            raw = self.segmenter.raw_mask(prep.small, prep.hsv, roi=prep.roi,
                                          out=self._raw_canvas.take(shape, prep.roi))
            if isinstance(self.tip_detector, TipDetector):
                # the tips are searched inside the ROI only: that is what the next frame must clear
                blobs = self._blob_canvas.take(shape, prep.roi)
                tips = self.tip_detector.detect(prep, marker, self._prev_tips, raw, blobs_out=blobs,
                                                support_box=prep.roi)
            else:
                tips = self.tip_detector.detect(prep, marker, self._prev_tips, raw)
        else:
            raw = self.segmenter.raw_mask(prep.small, prep.hsv)
            tips = self.tip_detector.detect(prep, marker, self._prev_tips, raw)
        t3 = time.perf_counter()
        return tips, self._silhouette(prep, marker, raw, tips.blobs), t3

    # ------------------------------------------------------------ tracking

    def _refresh_due(self) -> bool:
        """The ``track_refresh_frames`` safety net: a whole frame after that many tracked frames in a row."""
        n = self.settings.track_refresh_frames
        return n > 0 and self._tracked_run >= n

    def _track_roi(self, shape: tuple[int, ...]) -> Roi | None:
        """The last hand box grown by the tracking margin (processing resolution), or None."""
        box = self._hand_box
        if box is None:
            return None
        st = self.settings
        x0, y0, x1, y1 = box
        m = max(st.track_min_px, int(math.ceil(st.track_margin * max(x1 - x0, y1 - y0))))
        prev = self._prev_box
        if prev is not None:  # each side moved on as much again (constant velocity), never pulled in
            x0, y0 = min(x0, 2 * x0 - prev[0]), min(y0, 2 * y0 - prev[1])
            x1, y1 = max(x1, 2 * x1 - prev[2]), max(y1, 2 * y1 - prev[3])
        k = self.denoiser.settings.scale if isinstance(self.denoiser, Denoiser) else st.denoise.scale
        sw, sh = shape[1] // k, shape[0] // k
        return max(0, x0 - m), max(0, y0 - m), min(sw, x1 + m), min(sh, y1 + m)

    def _guard(self) -> int:
        """How near the ROI's edge (processing px) the hand may come before the frame is redone whole:
        the edge refinement reads ``edge_window_px`` around the boundary band."""
        return int(self.settings.segmentation.edge_window_px) + 3

    def _quad_inside(self, prep: Prepared, marker: MarkerPose) -> bool:
        assert prep.roi is not None
        lx, ly, hx, hy = self._quad_box(prep, marker)
        x0, y0, x1, y1 = prep.roi
        g = self._guard()
        h, w = prep.small_shape
        return bool((x0 == 0 or lx >= x0 + g) and (y0 == 0 or ly >= y0 + g)
                    and (x1 == w or hx <= x1 - 1 - g) and (y1 == h or hy <= y1 - 1 - g))

    def _reaches_roi_edge(self, bbox: tuple[int, int, int, int], shape: tuple[int, ...], roi: Roi) -> bool:
        """True when the hand mask (box ``bbox``) comes within the guard of an ROI side that is not
        the frame's edge."""
        x, y, bw, bh = bbox
        if bw == 0 or bh == 0:
            return True  # the hand vanished from the ROI: look at the whole frame
        x0, y0, x1, y1 = roi
        h, w = shape[:2]
        g = self._guard()
        return bool((x0 > 0 and x < x0 + g) or (y0 > 0 and y < y0 + g)
                    or (x1 < w and x + bw > x1 - g) or (y1 < h and y + bh > y1 - g))

    def _box(self, prep: Prepared, marker: MarkerPose | None, bbox: tuple[int, int, int, int],
             shape: tuple[int, ...], tips_px: npt.NDArray[np.float64] | None = None) -> Roi | None:
        """The hand's box in this frame (mask box ``bbox``, marker quad and the visible tips ``tips_px``,
        full-resolution (k, 2): a tip whose finger is cut off the hand's mask still lies in it), the next
        frame's ROI seed; None without marker."""
        if marker is None:
            return None
        lx, ly, hx, hy = self._quad_box(prep, marker)
        lx, ly, hx, hy = math.floor(lx), math.floor(ly), math.ceil(hx) + 1, math.ceil(hy) + 1
        x, y, bw, bh = bbox
        if bw and bh:
            lx, ly, hx, hy = min(lx, x), min(ly, y), max(hx, x + bw), max(hy, y + bh)
        if tips_px is not None and len(tips_px):
            tips_px = tips_px[np.isfinite(tips_px).all(axis=1)]  # a detector's NaN tip widens nothing
        if tips_px is not None and len(tips_px):
            for tx, ty in prep.to_small(tips_px).tolist():
                lx, ly, hx, hy = min(lx, math.floor(tx)), min(ly, math.floor(ty)), \
                    max(hx, math.ceil(tx) + 1), max(hy, math.ceil(ty) + 1)
        h, w = shape[:2]
        x0, y0 = int(max(0, lx)), int(max(0, ly))
        x1, y1 = int(min(w, hx)), int(min(h, hy))
        return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None

    def _grown_quad(self, marker: MarkerPose) -> npt.NDArray[np.float64]:
        c = marker.corners_px
        mid = c.mean(axis=0)
        return mid + (c - mid) * self.settings.marker_fill

    def _quad_small(self, prep: Prepared, marker: MarkerPose) -> npt.NDArray[np.float64]:
        """The grown marker quad (4, 2) at the processing resolution; worked out once per frame."""
        memo = self._quad_memo
        if memo is None or memo[0] is not marker or memo[1] != prep.scale:
            memo = self._quad_memo = (marker, prep.scale, prep.to_small(self._grown_quad(marker)))
        return memo[2]

    def _quad_box(self, prep: Prepared, marker: MarkerPose) -> tuple[float, float, float, float]:
        """min x, min y, max x, max y of :meth:`_quad_small`."""
        (ax, ay), (bx, by), (cx, cy), (dx, dy) = self._quad_small(prep, marker).tolist()
        return min(ax, bx, cx, dx), min(ay, by, cy, dy), max(ax, bx, cx, dx), max(ay, by, cy, dy)

    def _update_tracks(self, tips: npt.NDArray[np.float64], vis: npt.NDArray[np.bool_]) -> None:
        hold = self.settings.tip_hold_frames
        lost, prev = self._lost_for, self._prev_tips
        for i, seen in enumerate(vis.tolist()):  # five fingers: plain indexing beats numpy's masks here
            if seen:
                lost[i] = 0
                prev[i] = tips[i]
            else:
                lost[i] += 1
                if lost[i] > hold:
                    prev[i] = np.nan

    def _silhouette(self, prep: Prepared, marker: MarkerPose | None, raw: MaskBuffer, blobs: MaskBuffer) -> _Hand:
        """Hand mask (processing resolution, whole frame) and its features.

        Tracked (``prep.roi``), the clean-up runs on the ROI only: the hand lies inside it with a
        guard band (else the frame is redone whole), so the result is the whole-frame one.
        """
        x0 = y0 = 0
        small = prep.small
        if prep.roi is not None:
            x0, y0, x1, y1 = prep.roi
            raw, blobs, small = raw[y0:y1, x0:x1], blobs[y0:y1, x0:x1], small[y0:y1, x0:x1]
        # marker/skin mixed pixels at a tip's rim have a hue between both ranges: grow the tip
        # pixels by one so skin and marker join (the boundary is re-decided by refine_edges)
        extra = cv2.dilate(blobs, _K3)  # a new array: the marker quad may be drawn into it
        seed = None
        if marker is not None:
            quad = self._quad_small(prep, marker) - (x0, y0)
            cv2.fillConvexPoly(extra, np.round(quad * 16).astype(np.int32), 255, cv2.LINE_8, 4)
            q = prep.to_small(marker.corners_px.mean(axis=0))
            seed = (float(q[0]) - x0, float(q[1]) - y0)
        part, outline = self.segmenter.finish_outlined(raw, small, extra, seed)
        if prep.roi is None:
            mask = part
        else:
            mask = np.zeros(prep.small_shape, np.uint8)
            mask[y0:y0 + part.shape[0], x0:x0 + part.shape[1]] = part
        # the kept component's box is its outline's (every pixel lies inside it)
        bx, by, bw, bh = cv2.boundingRect(part if outline is None else outline)
        hand = _Hand(mask, part, (x0, y0), (bx + x0, by + y0, bw, bh) if bw and bh else (0, 0, 0, 0), None)
        if marker is None:
            return hand
        fx, fy, cx, cy = self._intrinsics(prep, x0, y0)
        sil = silhouette_features(part, marker.rotation, marker.position_mm, self.marker_center_mm,
                                  fx, fy, cx, cy, pixel_scale=prep.scale, outline=outline)
        return hand._replace(features=sil)


def frontend_factory(ctx: Any) -> FrontEnd:
    """ExtractorFactory of the default front end; its options come from the ``frontend`` setting."""
    return FrontEnd(ctx.hand, ctx.camera, ctx.settings.frontend)


@hookimpl
def glovedrv_register_feature_extractors(register: Register) -> None:
    """Built-in plugin: the default front end, registered as ``default``."""
    register("default", frontend_factory)
