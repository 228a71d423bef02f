"""The size step of ``glovedrv setup``'s calibration: the user's hand scale and finger lengths from the
calibration capture's open flat hand (docs/setup.md, "Hand size and finger lengths").

The estimator's online hand size (:mod:`glovedrv.estimation.handsize`) read on the frames of the capture's
open-hand holds, where the motion asks for a flat hand (so the open pose it assumes is all zeros):

1. **hand scale** -- each frame's reading is the median of its visible long fingers' scales; the fit is
   the median over frames. The profile is scaled by it (:func:`glovedrv.profile.scale.scaled`: segment
   lengths, knuckles, radii, palm) when it is more than :data:`MIN_SCALE_CHANGE` off.
2. **finger lengths** -- on the rescaled profile, each long finger's length factor with its knuckle where
   the profile now has it (:func:`glovedrv.estimation.handsize.finger_length_factors`), the median over
   frames; a finger more than :data:`MIN_LENGTH_CHANGE` off gets its three segments multiplied by it.

Fits outside :data:`SCALE_RANGE` / :data:`LENGTH_RANGE`, or from fewer than :data:`MIN_FRAMES` frames,
are not applied (a warning says why). The tables and the posture prior are built afterwards, for the
final geometry.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from glovedrv.estimation.handsize import finger_length_factors, finger_rays, finger_scales
from glovedrv.kinematics import HandGeometry
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.profile.scale import scaled
from glovedrv.types import Features, Frame

log = logging.getLogger(__name__)

FLAT_POSE_DEG = (0.0, 0.0, 0.0, 0.0)  # the calibration motion's open holds: the hand flat
MIN_FRAMES = 5
# relative: smaller corrections are left out (the profile's own rendered hand reads about 1 % small)
MIN_SCALE_CHANGE = 0.02
MIN_LENGTH_CHANGE = 0.01
SCALE_RANGE = (0.8, 1.25)
LENGTH_RANGE = (0.85, 1.15)
LONG = ("index", "middle", "ring", "little")


@dataclass(frozen=True)
class SizeFit:
    """What the open-hand frames say about the profile's size."""

    scale: float  # hand scale against the profile (NaN: no fit)
    length_factors: tuple[float, float, float, float]  # index..little, on the rescaled profile (NaN: no fit)
    frames: int  # frames that gave a hand-scale reading
    spread: float  # interquartile range of the per-frame scale readings


def _median_rows(rows: list[list[float]]) -> list[float]:
    a = np.asarray(rows, dtype=float).reshape(-1, 5)
    out = []
    for j in range(5):
        col = a[:, j][np.isfinite(a[:, j])]
        out.append(float(np.median(col)) if len(col) >= MIN_FRAMES else float("nan"))
    return out


def fit_size(features: Sequence[Features], hand: HandProfile, camera: CameraProfile) -> SizeFit:
    """The hand scale and per-finger length factors from flat open-hand ``features`` (module docstring)."""
    geom = HandGeometry.from_profile(hand)
    rays = finger_rays(geom, FLAT_POSE_DEG)
    per_frame = []
    for f in features:
        vals = [v for v in finger_scales(f, rays, camera, geom.mirror) if v == v]
        if len(vals) >= 2:
            per_frame.append(float(np.median(vals)))
    if len(per_frame) < MIN_FRAMES:
        return SizeFit(float("nan"), (float("nan"),) * 4, len(per_frame), float("nan"))  # type: ignore[arg-type]
    s = float(np.median(per_frame))
    q1, q3 = np.percentile(per_frame, [25, 75])
    sized = _rescaled(hand, s)
    g2 = HandGeometry.from_profile(sized)
    rays2 = finger_rays(g2, FLAT_POSE_DEG)
    # the features were measured at the real scene: read the rescaled profile there directly (no rescaling)
    lf = _median_rows([finger_length_factors(f, rays2, camera, g2.mirror) for f in features])
    return SizeFit(s, (lf[1], lf[2], lf[3], lf[4]), len(per_frame), float(q3 - q1))


def _rescaled(hand: HandProfile, s: float) -> HandProfile:
    a = hand.anthropometry
    return scaled(hand, a.hand_length_mm * s, a.hand_breadth_mm * s)


def apply_fit(hand: HandProfile, fit: SizeFit) -> tuple[HandProfile, list[str], list[str]]:
    """``hand`` with the fit applied: (profile, what changed, warnings)."""
    changes: list[str] = []
    warnings: list[str] = []
    if not np.isfinite(fit.scale):
        return hand, changes, [f"hand size: only {fit.frames} open-hand frames with two or more fingertips in view "
                               f"(need {MIN_FRAMES}); kept the geometry"]
    if not SCALE_RANGE[0] <= fit.scale <= SCALE_RANGE[1]:
        return hand, changes, [f"hand size: the open hand reads {fit.scale:.2f}x the profile, outside "
                               f"{SCALE_RANGE[0]}-{SCALE_RANGE[1]}; kept the geometry (is the marker's size right?)"]
    out = hand
    if abs(fit.scale - 1.0) > MIN_SCALE_CHANGE:
        out = _rescaled(hand, fit.scale).model_copy(update={"name": hand.name, "description": hand.description})
        changes.append(f"hand scaled {fit.scale:.3f}x (from {fit.frames} frames)")
    data = out.model_dump(mode="python")
    for f, k in zip(LONG, fit.length_factors, strict=True):
        if not np.isfinite(k):
            continue
        if not LENGTH_RANGE[0] <= k <= LENGTH_RANGE[1]:
            warnings.append(f"hand size: {f} reads {k:.2f}x its length, outside {LENGTH_RANGE[0]}-{LENGTH_RANGE[1]}; "
                            "kept it")
            continue
        if abs(k - 1.0) > MIN_LENGTH_CHANGE:
            seg = data["fingers"][f]["lengths_mm"]
            data["fingers"][f]["lengths_mm"] = {n: round(v * k, 2) for n, v in seg.items()}
            changes.append(f"{f} length {k:.3f}x")
    return HandProfile.model_validate(data), changes, warnings


def step_hand_size(frames: Sequence[Frame], open_mask: Sequence[bool], hand: HandProfile, camera: CameraProfile,
                   say: Callable[[str], None]) -> tuple[HandProfile, list[str]]:
    """Fit and apply the size from the capture's open-hand frames (``open_mask``), with a progress bar."""
    from glovedrv.features.frontend import FrontEnd
    from glovedrv.setup.wizard import progress_bar

    chosen = [fr for fr, ok in zip(frames, open_mask, strict=True) if ok]
    fe = FrontEnd(hand, camera)
    feats = []
    with progress_bar(len(chosen), "hand size") as bar:
        for fr in chosen:
            feats.append(fe.extract(fr))
            bar.update(1)
    fit = fit_size(feats, hand, camera)
    out, changes, warnings = apply_fit(hand, fit)
    for w in warnings:
        say(f"  warning: {w}")
    say("hand size: " + ("; ".join(changes) if changes else
                         f"the profile's size fits (scale {fit.scale:.3f}, {fit.frames} frames)"))
    return out, warnings
