"""Online hand-size adaptation of the silhouette features (beyond the thesis; policy ``best``).

The tables and the posture prior map the silhouette's metric area A, hull perimeter P and aspect to
flexion, and they were rendered from the *profile's* hand. A user whose hand is a few percent longer
or broader than the profile (every user: profiles are measured or scaled from two numbers) has a
silhouette that is larger by about that much squared at *every* pose, so a clenched fist reads as a
half-open hand: on the held-out bench a hand 5.5 % longer than its profile made a held fist's hidden
joints 20-28 deg too open. Nothing per-frame can tell "bigger hand" from "less flexed".

The frames where every tip is visible can: their joints come from IK, so the profile's model can be
rendered at exactly that pose and wrist, and the ratio observed / modelled of A, P and aspect is the
hand's (and the front end's) systematic scale against the model. :class:`SilhouetteScale` keeps the
median of the last ``window`` (15) such log-ratios -- each a 320x240 silhouette render, the tables'
own render size, about 0.4 ms; every eligible frame until ``min_samples`` (3) exist, then at most
one every ``every`` (3) frames, so the cost stays a third of a render per all-visible frame while
the window still follows the latest poses (the ratio is somewhat pose-dependent, so recent samples
matter) -- and divides the features by it before the table / posture look-ups. Until
``min_samples`` samples exist it changes nothing. Ratios beyond ``max_log`` (a failed
segmentation, a hand half out of the image) are not recorded.

This uses only the stream's own evidence (never the truth), costs one small render on a few frames,
and is off in the thesis-faithful policy.
"""

from __future__ import annotations

import functools
import logging
import math
from collections import deque
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.temporal.util import fast_replace
from glovedrv.types import Features, SilhouetteFeatures

if TYPE_CHECKING:
    from glovedrv.render import SyntheticCamera
    from glovedrv.render.scene import Lens

log = logging.getLogger(__name__)

RENDER_SIZE = (320, 240)  # the table generator's and posture library's render size: area at 160x120 reads ~5 % larger


class SilhouetteScale:
    """Median observed / modelled (area, perimeter, aspect) ratio over recent all-visible frames."""

    def __init__(self, prof: HandProfile, camera: CameraProfile, *, window: int = 15, every: int = 3,
                 min_samples: int = 3, max_log: float = 0.35, size: tuple[int, int] = RENDER_SIZE,
                 aspect: bool = True) -> None:
        self.prof, self.camera = prof, camera
        self.window, self.every, self.min_samples, self.max_log = int(window), int(every), int(min_samples), max_log
        self.size = size
        self.aspect = bool(aspect)
        self._centre = np.asarray(prof.markers.aruco.center_mm, dtype=float)
        self.reset()

    @functools.cached_property
    def _cam(self) -> SyntheticCamera:
        """The profile's hand through ``camera``: made at the first sample (in ``observe``, after a frame's output;
        a full synthetic camera's background and textures take ~30 ms), not before the first estimate."""
        from glovedrv.render import RenderOptions, SyntheticCamera

        return SyntheticCamera(self.prof, self.camera, RenderOptions(markers=True))

    @functools.cached_property
    def _lens(self) -> Lens:
        return self._cam.lens_for(self.size)

    def reset(self) -> None:
        self._logs: deque[tuple[float, float, float]] = deque(maxlen=self.window)
        self._since = self.every  # sample the first eligible frame at once
        self._ratio: tuple[float, float, float] | None = None

    @property
    def samples(self) -> int:
        return len(self._logs)

    def log_ratio(self) -> tuple[float, float, float] | None:
        """(log A ratio, log P ratio, log aspect ratio), or None while there are too few samples."""
        return self._ratio

    def observe(self, ctx: EstimationContext, answers: Mapping[int, FingerAnswer] | None = None) -> None:
        """Record a sample when every tip was seen and solved by IK this frame (``answers``, else
        ``ctx.answers``)."""
        if answers is None:
            answers = ctx.answers
        self._since += 1
        f = ctx.features
        every = self.every if len(self._logs) >= self.min_samples else 1  # start adapting as soon as possible
        if self._since < every or f.marker is None or f.silhouette is None:
            return
        if not bool(np.all(f.tip_visible)) or any(r not in answers or answers[r].source != "ik" for r in range(5)):
            return
        sil = f.silhouette
        if not (sil.area_mm2 > 0 and sil.perimeter_mm > 0 and math.isfinite(sil.aspect) and sil.aspect > 0):
            return
        from glovedrv.features.silhouette import silhouette_features

        angles = np.stack([np.asarray(answers[r].angles_deg, dtype=float) for r in range(5)])
        wrist = f.marker.wrist()
        mask = self._cam.render_silhouette(self._cam.rendered_angles(angles[None])[0], wrist, self.size)
        m = silhouette_features(mask, f.marker.rotation, f.marker.position_mm, self._centre, self._lens.fx,
                                self._lens.fy, self._lens.cx, self._lens.cy)
        if not (m.area_mm2 > 0 and m.perimeter_mm > 0 and math.isfinite(m.aspect) and m.aspect > 0):
            return
        logs = (math.log(sil.area_mm2 / m.area_mm2), math.log(sil.perimeter_mm / m.perimeter_mm),
                math.log(sil.aspect / m.aspect))
        self._since = 0
        if max(abs(v) for v in logs) > self.max_log:
            return
        self._logs.append(logs)
        if len(self._logs) >= self.min_samples:
            m = np.median(np.asarray(self._logs), axis=0)
            self._ratio = (float(m[0]), float(m[1]), float(m[2]))

    def correct(self, features: Features) -> Features:
        """``features`` with the silhouette divided by the current ratio (unchanged without one)."""
        r = self.log_ratio()
        s = features.silhouette
        if r is None or s is None:
            return features
        ka, kp, kx = (math.exp(-v) for v in r)
        if not self.aspect:
            kx = 1.0
        sil: SilhouetteFeatures = fast_replace(s, area_px=s.area_px * ka, area_norm=s.area_norm * ka,
                                               area_mm2=s.area_mm2 * ka, hull_perimeter_px=s.hull_perimeter_px * kp,
                                               perimeter_norm=s.perimeter_norm * kp, perimeter_mm=s.perimeter_mm * kp,
                                               aspect=s.aspect * kx)
        return fast_replace(features, silhouette=sil)
