"""Online hand size: the user's hand scale against the profile, learnt from frames with visible tips.

Everything the estimator measures in millimetres -- IK's finger chains and knuckle positions, the
silhouette's metric area and perimeter that the tables and the posture prior map to flexion, the
outline's reach -- assumes the profile's hand. A hand 10 % larger reads as a less flexed hand of the
profile's size (a clenched fist as a half-open hand), a smaller one as more flexed.

**The scene, rescaled.** A hand ``s`` times the profile's at hand origin ``O`` forms exactly the same
image as the profile's hand at ``O / s`` (the whole scene scaled about the camera centre). So the
estimator does not need tables or models of another size: :meth:`HandSize.apply` hands the strategies
the frame's features as the profile's hand would have produced them -- marker position divided by
``s``, metric silhouette area by ``s^2``, hull perimeter by ``s``, outline reach re-measured from the
profile's knuckles on the rescaled plane -- and every metric model (IK, tables, posture prior, outline
refiner, size adaptation) then reads a hand of the profile's size. The estimate's wrist stays the
measured one. Tip pixels, the marker's rotation and the aspect ratio do not change.

**The evidence.** An open hand's fingertips: with every joint near its rest flexion
(:data:`OPEN_POSE_DEG`) a finger's tip lies on a known plane of the finger's base frame at a known
distance from its knuckle, and the tip's camera ray crosses that plane where the scaled finger
reaches it -- a quadratic in ``1 / s`` per visible long-finger tip (:func:`finger_scales`). A bent
finger reads smaller than it is (its tip is nearer the knuckle), never larger, so the hand's scale is
taken from the *upper envelope* of each finger's readings: per long finger, a short running median of
its readings rejects single-frame outliers, and the finger's envelope follows readings above it
quickly (``attack``), readings a little below it slowly (``release``, within ``release_band``) and
ignores readings far below (bent fingers: a fist held with visible tips for minutes does not shrink the
hand). A finger's envelope starts from its first reading and is kept while its tip is hidden, so a
finger seen open before it curled still counts when only the others are left in view. The hand's
reading is the median of the fingers' envelopes, once at least :attr:`HandSizeSettings.min_fingers`
fingers have one and ``init_frames`` frames gave a reading (frames with at least ``min_fingers``
long-finger tips in view); until then, and without evidence, the scale is 1 (the profile). It is
bounded to ``[min_scale, max_scale]`` (+-20 %) and pulled toward 1 by a prior worth ``prior_frames``
readings. An estimate within ``dead_band`` (4 %) of 1 is applied as 1: the profile's own hand reads
within it (held flat it reads about 3.5 % large, relaxed it scatters by about 2 %), and a well-fitted
profile (``glovedrv setup``) then reads exactly as without it.

Off in the thesis-faithful policy (setting ``online_size``); kept across cuts (the same hand), reset on
a new sequence. Cost: a few microseconds of plain arithmetic per frame (no render, no table).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from glovedrv.features.outline import FingerSectors
from glovedrv.kinematics import HandGeometry
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.temporal.util import fast_replace
from glovedrv.types import Features

log = logging.getLogger(__name__)

# a relaxed open finger (mp_flex, mp_abd, pip, dip), degrees: the posture the evidence assumes (a flat hand
# reads about 3.5 % large, one with every joint bent up to 10 deg about right)
OPEN_POSE_DEG = (4.0, 0.0, 4.0, 3.0)


@dataclass(frozen=True)
class HandSizeSettings:
    """How readings become the estimate (module docstring)."""

    min_scale: float = 0.8
    max_scale: float = 1.2
    min_fingers: int = 2  # fingers with an envelope the hand's reading needs (and visible tips a frame needs to count)
    median_frames: int = 3  # per finger, running median over this many readings before its envelope
    init_frames: int = 3  # readings (frames) before the estimate leaves 1
    attack: float = 0.5  # share of a higher reading's excess taken per frame
    release: float = 0.01  # share of a lower reading's shortfall taken per frame ...
    release_band: float = 0.05  # ... when it is at most this much (relative) below: a bent finger's is not
    prior_frames: float = 1.0  # weight of the prior (scale 1) in readings
    # an estimate within this (relative) of 1 is applied as 1: the profile's own hand reads within it, flat
    # (+3.5 %: the assumed open finger is bent) or relaxed (the readings' scatter, about 2 %)
    dead_band: float = 0.04


@dataclass(frozen=True)
class _FingerRays:
    """Per long finger, the profile's base frame and open-pose tip (plain floats for the per-frame path)."""

    base_rot: list[list[list[float]]]  # (5, 3, 3) columns = base axes in the hand frame (canonical)
    base_pos: list[list[float]]  # (5, 3) canonical hand frame, mm
    tip_y_mm: list[float]  # (5,) open-pose tip's distance from the base axis (in the finger plane)
    tip_z_mm: list[float]  # (5,) open-pose tip's depth below the base frame's x-y plane (toward the palm)


def finger_rays(geom: HandGeometry, open_pose_deg: tuple[float, float, float, float]) -> _FingerRays:
    from glovedrv.ik.fingers import finger_tip_base

    tips = finger_tip_base(np.broadcast_to(np.asarray(open_pose_deg, float), (5, 4)), geom.lengths)
    return _FingerRays(geom.base_rot.tolist(), geom.base_pos.tolist(),
                       [float(math.hypot(t[0], t[1])) for t in tips], [float(t[2]) for t in tips])


def _undistorted(pixels: npt.NDArray[np.float64], camera: CameraProfile) -> list[tuple[float, float]]:
    """Normalised image coordinates (x / z, y / z) of ``pixels`` (F, 2)."""
    k = camera.intrinsics
    if not any(camera.distortion):
        return [((u - k.cx) / k.fx, (v - k.cy) / k.fy) for u, v in pixels.tolist()]
    import cv2

    kmat = np.array([[k.fx, 0, k.cx], [0, k.fy, k.cy], [0, 0, 1.0]])
    und = cv2.undistortPoints(pixels.reshape(-1, 1, 2), kmat, np.asarray(camera.distortion, dtype=float))
    return [(float(a), float(b)) for a, b in und.reshape(-1, 2).tolist()]


def _plane_crossings(features: Features, rays: _FingerRays, camera: CameraProfile, mirror: bool,
                     ) -> list[tuple[int, float, float, float, float, float, float]]:
    """Per visible long-finger tip: (row, px, qx, py, qy, az / ez, (z0 + bz) / ez) -- where its ray meets the
    open-pose tip plane of the finger's base frame at hand scale ``1 / u``: x = px u + qx, y = py u + qy, at
    ray parameter lambda = (z0 + bz) / ez - u az / ez (rays that run parallel to the plane left out)."""
    m = features.marker
    rows = [r for r in range(1, 5) if bool(features.tip_visible[r])]
    if m is None or not rows:
        return []
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(m.rotation, dtype=float).tolist()
    p0, p1, p2 = np.asarray(m.position_mm, dtype=float).tolist()
    sgn = -1.0 if mirror else 1.0
    cx = -(r00 * p0 + r10 * p1 + r20 * p2) * sgn  # camera centre in the (canonical) hand frame, scale 1
    cy = -(r01 * p0 + r11 * p1 + r21 * p2)
    cz = -(r02 * p0 + r12 * p1 + r22 * p2)
    out = []
    norm = _undistorted(np.asarray(features.tips_px, dtype=float)[rows], camera)
    for row, (a, b) in zip(rows, norm, strict=True):
        dx = (a * r00 + b * r10 + r20) * sgn  # ray direction in the hand frame (unnormalised)
        dy = a * r01 + b * r11 + r21
        dz = a * r02 + b * r12 + r22
        rb, bp = rays.base_rot[row], rays.base_pos[row]
        # in the finger's base frame: camera centre c_b(u) = u * A - B (u = 1 / s), direction E
        ax = cx * rb[0][0] + cy * rb[1][0] + cz * rb[2][0]
        ay = cx * rb[0][1] + cy * rb[1][1] + cz * rb[2][1]
        az = cx * rb[0][2] + cy * rb[1][2] + cz * rb[2][2]
        bx = bp[0] * rb[0][0] + bp[1] * rb[1][0] + bp[2] * rb[2][0]
        by = bp[0] * rb[0][1] + bp[1] * rb[1][1] + bp[2] * rb[2][1]
        bz = bp[0] * rb[0][2] + bp[1] * rb[1][2] + bp[2] * rb[2][2]
        ex = dx * rb[0][0] + dy * rb[1][0] + dz * rb[2][0]
        ey = dx * rb[0][1] + dy * rb[1][1] + dz * rb[2][1]
        ez = dx * rb[0][2] + dy * rb[1][2] + dz * rb[2][2]
        if abs(ez) < 1e-9:
            continue
        z0 = rays.tip_z_mm[row]
        # the ray meets the plane z = z0 at lambda = (z0 - u az + bz) / ez, where x, y are linear in u
        out.append((row, ax - az * ex / ez, -bx + (z0 + bz) * ex / ez, ay - az * ey / ez, -by + (z0 + bz) * ey / ez,
                    az / ez, (z0 + bz) / ez))
    return out


def finger_scales(features: Features, rays: _FingerRays, camera: CameraProfile, mirror: bool = False,
                  ) -> list[float]:
    """(5,) per finger, the hand scale at which its visible tip's ray meets the open-pose finger (NaN: the
    thumb, a hidden tip, no marker, no solution). The scale is about the hand-frame origin, for the whole
    hand (knuckles and finger alike)."""
    out = [math.nan] * 5
    for row, px, qx, py, qy, k_lam, lam0 in _plane_crossings(features, rays, camera, mirror):
        y0 = rays.tip_y_mm[row]
        # the scaled finger reaches the crossing when x^2 + y^2 = y0^2: a quadratic in u
        qa, qb, qc = px * px + py * py, 2.0 * (px * qx + py * qy), qx * qx + qy * qy - y0 * y0
        disc = qb * qb - 4.0 * qa * qc
        if qa <= 0.0 or disc < 0.0:
            continue
        best = math.nan
        for sign in (1.0, -1.0):
            u = (-qb + sign * math.sqrt(disc)) / (2.0 * qa)
            if u > 0.0 and lam0 - u * k_lam > 0.0 and (math.isnan(best) or abs(1.0 / u - 1.0) < abs(best - 1.0)):
                best = 1.0 / u
        out[row] = best
    return out


def finger_length_factors(features: Features, rays: _FingerRays, camera: CameraProfile, mirror: bool = False,
                          ) -> list[float]:
    """(5,) per finger, the factor on its length (knuckle where the profile has it) at which its visible tip's
    ray meets the open-pose finger (NaN: thumb, hidden tip, no marker). Exact for a flat open pose (tip
    plane z = 0); a bent open pose's tip depth is taken at the profile's length."""
    out = [math.nan] * 5
    for row, px, qx, py, qy, k_lam, lam0 in _plane_crossings(features, rays, camera, mirror):
        if lam0 - k_lam > 0.0:
            out[row] = math.hypot(px + qx, py + qy) / rays.tip_y_mm[row]
    return out


class HandSize:
    """The stream's hand scale against the profile (module docstring); ``observe`` then ``apply`` per frame."""

    def __init__(self, hand: HandProfile, camera: CameraProfile, settings: HandSizeSettings | None = None,
                 *, open_pose_deg: tuple[float, float, float, float] = OPEN_POSE_DEG) -> None:
        self.settings = settings or HandSizeSettings()
        self.camera = camera
        geom = HandGeometry.from_profile(hand)
        self._mirror = bool(geom.mirror)
        self._rays = finger_rays(geom, open_pose_deg)
        sectors = FingerSectors.from_profile(hand)
        with np.errstate(invalid="ignore"):
            self._reach_base = np.einsum("ij,ij->i", sectors.base_mm[:, :2], sectors.dir_xy)  # (5,) NaN thumb
        self.reset()

    def reset(self) -> None:
        """A new sequence (maybe another hand): back to the profile's size."""
        n = max(1, self.settings.median_frames)
        self._recent: list[deque[float]] = [deque(maxlen=n) for _ in range(5)]  # per finger, its last readings
        self._envelope: list[float | None] = [None] * 5  # per finger (the thumb's stays None)
        self.readings = 0  # frames that gave a reading
        self.estimate = 1.0  # what the readings say
        self.scale = 1.0  # what is applied (1 within the dead band)

    @property
    def finger_envelopes(self) -> tuple[float, ...]:
        """(5,) each finger's envelope so far (NaN: the thumb, or no reading yet)."""
        return tuple(math.nan if e is None else float(e) for e in self._envelope)

    def _follow(self, row: int, value: float) -> None:
        """Finger ``row``'s reading ``value`` into its running median and envelope."""
        st = self.settings
        recent = self._recent[row]
        recent.append(value)
        smooth = sorted(recent)[len(recent) // 2]
        env = self._envelope[row]
        if env is None:
            self._envelope[row] = smooth
        elif smooth > env:
            self._envelope[row] = env + st.attack * (smooth - env)
        elif smooth >= env * (1.0 - st.release_band):
            self._envelope[row] = env - st.release * (env - smooth)

    def observe(self, features: Features) -> float | None:
        """Take this frame's readings (when it has any) into the estimate; returns the hand's reading (the
        median of the fingers' envelopes) when the frame gave one."""
        st = self.settings
        vals = finger_scales(features, self._rays, self.camera, self._mirror)
        rows = [r for r in range(1, 5) if vals[r] == vals[r]]
        if not rows:
            return None
        for r in rows:
            self._follow(r, min(max(vals[r], st.min_scale), st.max_scale))
        if len(rows) >= st.min_fingers:
            self.readings += 1
        envs = sorted(e for e in self._envelope if e is not None)
        n = len(envs)
        if n < max(1, st.min_fingers) or self.readings < max(1, st.init_frames):
            return None
        reading = envs[n // 2] if n % 2 else 0.5 * (envs[n // 2 - 1] + envs[n // 2])
        w = min(self.readings, 1_000_000)
        s = (w * reading + st.prior_frames) / (w + st.prior_frames)
        self.estimate = min(max(s, st.min_scale), st.max_scale)
        self.scale = 1.0 if abs(self.estimate - 1.0) < st.dead_band else self.estimate
        return reading

    def apply(self, features: Features) -> Features:
        """``features`` as the profile's hand at the learnt scale would have produced them (unchanged at 1)."""
        s = self.scale
        m = features.marker
        if s == 1.0 or m is None:
            return features
        changes: dict[str, object] = {"marker": fast_replace(m, position_mm=np.asarray(m.position_mm) / s)}
        sil = features.silhouette
        if sil is not None:
            k2 = 1.0 / (s * s)
            changes["silhouette"] = fast_replace(sil, area_norm=sil.area_norm * k2, area_mm2=sil.area_mm2 * k2,
                                                 perimeter_norm=sil.perimeter_norm / s,
                                                 perimeter_mm=sil.perimeter_mm / s)
        reach = features.finger_reach_mm
        if reach is not None:  # along-finger distance from the profile's knuckle, on the rescaled plane
            b = self._reach_base
            changes["finger_reach_mm"] = (np.asarray(reach, dtype=float) + b) / s - b
        return fast_replace(features, **changes)
