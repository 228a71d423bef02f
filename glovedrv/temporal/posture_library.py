"""The posture prior's library: synthetic whole-hand postures and how often each would hide its tips.

**The prior** (:func:`grasp_library`): synthetic whole-hand postures from parametric grasp families
-- none of them a benchmark keyframe:

- *synergy grasps*: one shared flexion level with correlated per-finger deviations (neighbouring
  fingers move together: a Gaussian whose correlation falls off with the distance between fingers),
  MP from a perturbed S cubic, DIP = k PIP (perturbed);
- *wraps* around a sphere or cylinder of radius 15..60 mm: each finger's total curl is its length
  over the radius, shared over MP, PIP and DIP as a wrap shares it;
- *gestures* (one third of the library): pointing, V / scissors, "rock on", three fingers, ... --
  each of the four fingers extended or folded, uniform over the 14 mixed patterns (all folded / all
  extended are the synergy grasps' ends), a folded finger's PIP and MP a half-normal 10 deg short of
  their limits, an extended one's 10 deg above 0 (DIP = k PIP, perturbed). The two grasp families
  share the rest 45 : 35. The gestures are there because the grasp families alone say "neighbours
  move together", which pulls a V sign's folded ring and little fingers toward the extended index
  and middle;
- optionally (``limit_shares``, off by default), *limit dwelling*: the four fingers clenched a
  few degrees short of their flexion limits (DIP 0.85-1.25 x the synergy, as a tight fist presses
  it), or flat near 0. Real hands rest at the ends of
  their ranges far more often than a uniform draw over the range says (a clenched fist is at the
  flexion limits, an open hand at 0; power grasps are the most used grasps in daily tasks, Bullock
  et al., IEEE Trans. Haptics 2013), and at the fist end the silhouette no longer changes, so
  there the prior decides. The a-priori shares :data:`LIMIT_SHARES` (10 % fist, 5 % flat) trade
  better fists for worse half-bent hands (docs/temporal.md, "The clenched fist"), so the default model
  is built without them;
- the thumb, independent of the fingers: CM palmar uniform, MP from its synergy with noise, IP = k MP
  (perturbed), CM radial from eq. 4.8 with noise.

**Hidden tips** (:func:`tip_visibility`, :func:`hidden_curve`): a sample of library postures at random
wrists is ray-cast as the renderer's ground truth does (glovedrv.render.occlusion); binned by each
finger's flexion it gives P(tip hidden | flexion), which lets the posture query use the fact that a tip
was *not* seen (docs/temporal.md, "The posture prior").
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from glovedrv.joints import CM_PALMAR, CM_RADIAL, DIP, MP_ABD, MP_FLEX, PIP, T_IP, T_MP, AnglesDeg
from glovedrv.kinematics import HandGeometry
from glovedrv.limits import JointLimits
from glovedrv.profile.models import HandProfile
from glovedrv.synergy import (
    dip_ratios,
    finger_flexion_pct,
    mp_from_pip_fingers,
    thumb_mp_from_cm,
    thumb_radial_from_total,
)

Arr = npt.NDArray[np.float64]

LIBRARY_SIZE = 100_000
# synergy grasps, wraps, gestures: the gestures get one third, the two grasp families share the rest 45 : 35
# (docs/temporal.md, "The library")
FAMILY_SHARES = (0.375, 0.2917, 0.3333)
# gestures: half-normal scatter (deg) of a folded finger's PIP / MP short of their limits, of an extended
# one's above 0
GESTURE_SCATTER_DEG = 10.0
# optional limit dwelling, shares of all postures (four fingers clenched at their flexion limits, flat at
# 0): the a-priori setting that was measured; off by default (docs/temporal.md, measured mixed)
LIMIT_SHARES = (0.10, 0.05)
LIBRARY_SEED = 20121
# P(tip hidden | flexion) is tabulated at these flexion percentages (thumb: total angle as a share of its
# range), from VISIBILITY_SAMPLE library postures ray-cast as the renderer's ground truth does
HIDDEN_GRID_PCT = np.linspace(0.0, 100.0, 21)
VISIBILITY_SAMPLE = 4000
VISIBLE_FRACTION = 0.35  # a tip counts as seen when this share of its marker shows (the front end's min_fraction)



def _finger_corr(rho: float = 0.6) -> Arr:
    d = np.abs(np.subtract.outer(np.arange(4), np.arange(4)))
    return rho ** d


FAMILY_NAMES = ("synergy", "wrap", "gesture", "limit")


def _families(rng: np.random.Generator, n: int, limit_shares: tuple[float, float],
              family_shares: Sequence[float]) -> npt.NDArray[np.intp]:
    dwell = float(sum(limit_shares))
    shares = np.asarray(family_shares, dtype=float) / float(sum(family_shares))
    if dwell > 0:
        return rng.choice(4, size=n, p=[*(shares * (1.0 - dwell)), dwell])
    return rng.choice(3, size=n, p=shares)


def library_families(n: int = LIBRARY_SIZE, seed: int = LIBRARY_SEED, limit_shares: tuple[float, float] = (0.0, 0.0),
                     family_shares: Sequence[float] = FAMILY_SHARES) -> npt.NDArray[np.intp]:
    """(n,) family of each :func:`grasp_library` posture, as an index into :data:`FAMILY_NAMES`."""
    return _families(np.random.default_rng(seed), n, limit_shares, family_shares)


def grasp_library(prof: HandProfile, n: int = LIBRARY_SIZE, seed: int = LIBRARY_SEED,
                  limit_shares: tuple[float, float] = (0.0, 0.0),
                  family_shares: Sequence[float] = FAMILY_SHARES) -> AnglesDeg:
    """(n, 5, 4) degrees of synthetic grasp postures (clamped); deterministic for a seed.

    ``limit_shares``: (fist, flat) shares of limit-dwelling postures, taken from the other families
    in proportion (e.g. :data:`LIMIT_SHARES`); (0, 0), the default, draws exactly as before.
    """
    rng = np.random.default_rng(seed)
    lim = JointLimits.from_profile(prof)
    k_dip = dip_ratios(prof)  # (4,): per-finger DIP / PIP
    geom = HandGeometry.from_profile(prof)
    chol = np.linalg.cholesky(_finger_corr() + 1e-9 * np.eye(4))
    a = np.zeros((n, 5, 4))
    dwell = float(sum(limit_shares))
    fam = _families(rng, n, limit_shares, family_shares)
    # --- synergy grasps
    i = np.flatnonzero(fam == 0)
    level = rng.uniform(0, 100, len(i))[:, None]
    dev = (rng.standard_normal((len(i), 4)) @ chol.T) * rng.uniform(3, 18, (len(i), 1))
    pip = np.clip(level + dev, 0, 100)
    a[i, 1:, PIP] = pip
    a[i, 1:, MP_FLEX] = mp_from_pip_fingers(prof, pip) + rng.normal(0, 8, pip.shape)
    a[i, 1:, DIP] = k_dip * pip * rng.uniform(0.7, 1.2, pip.shape)
    # --- wraps around an object of radius R: total curl = length / R, shared MP : PIP : DIP
    i = np.flatnonzero(fam == 1)
    radius = rng.uniform(15, 60, len(i))[:, None]
    length = geom.lengths[1:].sum(axis=1)[None]  # (1, 4)
    curl = np.degrees(length / radius) * rng.uniform(0.8, 1.1, (len(i), 4))
    share = np.array([0.30, 0.42, 0.28]) + rng.normal(0, 0.05, (len(i), 1, 3))
    share = np.clip(share, 0.1, None)
    share = share / share.sum(axis=-1, keepdims=True)
    a[i, 1:, MP_FLEX] = curl * share[..., 0]
    a[i, 1:, PIP] = curl * share[..., 1]
    a[i, 1:, DIP] = curl * share[..., 2]
    # --- gestures: some fingers extended, the others folded, near the ends of their flexion ranges with
    # scatter -- pointing, V / scissors, "rock on", three fingers, ...: uniform over the 14 mixed
    # extended / folded patterns (all folded and all extended are the synergy grasps' ends already)
    i = np.flatnonzero(fam == 2)
    pattern = rng.integers(1, 15, len(i))  # bit j set: finger j + 1 extended
    ext = (pattern[:, None] >> np.arange(4)) & 1 == 1
    hi = lim.hi[1:]  # (4, 4) upper limits of the fingers
    short = np.abs(rng.normal(0, GESTURE_SCATTER_DEG, (len(i), 4, 2)))  # folded: this far short of the limit
    lift = np.abs(rng.normal(0, GESTURE_SCATTER_DEG, (len(i), 4, 2)))  # extended: this far from 0
    pip = np.where(ext, lift[..., 0], hi[:, PIP] - short[..., 0])
    a[i, 1:, PIP] = pip
    a[i, 1:, MP_FLEX] = np.where(ext, lift[..., 1], hi[:, MP_FLEX] - short[..., 1])
    a[i, 1:, DIP] = k_dip * pip * rng.uniform(0.8, 1.15, pip.shape)
    # --- dwelling at the ends of the range (a clenched fist, a flat hand), LIMIT_SHARES of the family
    i = np.flatnonzero(fam == 3)
    fist = rng.random(len(i)) < (limit_shares[0] / dwell if dwell > 0 else 0.0)
    inward = np.abs(rng.normal(0, 4, (len(i), 4, 3)))  # a few degrees short of the limit
    pip = np.where(fist[:, None], hi[:, PIP] - inward[..., 0], inward[..., 0])
    a[i, 1:, PIP] = pip
    a[i, 1:, MP_FLEX] = np.where(fist[:, None], hi[:, MP_FLEX] - inward[..., 1], inward[..., 1])
    a[i, 1:, DIP] = np.where(fist[:, None], np.minimum(k_dip * pip * rng.uniform(0.85, 1.25, pip.shape), hi[:, DIP]),
                             k_dip * pip)
    # abduction: small, wider when extended
    ext_amount = 1.0 - np.clip(a[:, 1:, PIP] / 100.0, 0, 1)
    a[:, 1:, MP_ABD] = rng.normal(0, 9, (n, 4)) * ext_amount * np.array([1.0, 0.7, 0.8, 1.2])
    # --- thumb, independent of the fingers
    cm = rng.uniform(0, 90, n)
    mp = thumb_mp_from_cm(prof, cm) + rng.normal(0, 8, n)
    a[:, 0, CM_PALMAR] = cm
    a[:, 0, T_MP] = mp
    a[:, 0, T_IP] = prof.synergies.ip_per_mp * mp * rng.uniform(0.7, 1.2, n)
    total = a[:, 0, CM_PALMAR] + a[:, 0, T_MP] + a[:, 0, T_IP]
    a[:, 0, CM_RADIAL] = thumb_radial_from_total(prof, total) + rng.normal(0, 6, n)
    return lim.clamp(a)


def flexion_share_pct(angles_deg: AnglesDeg, prof: HandProfile) -> Arr:
    """(..., 5) flexion of each finger in % of its range: thumb CM palmar + MP + IP, the others DIP + PIP + MP."""
    a = np.asarray(angles_deg, dtype=float)
    hi = JointLimits.from_profile(prof).hi
    thumb = a[..., 0, [CM_PALMAR, T_MP, T_IP]].sum(axis=-1) / hi[0, [CM_PALMAR, T_MP, T_IP]].sum() * 100.0
    return np.concatenate([thumb[..., None], finger_flexion_pct(a, prof)], axis=-1)


def tip_visibility(sc: Any, angles_deg: AnglesDeg, wrists: Sequence[Any], size: tuple[int, int]) -> Arr:
    """(N, 5) visible share of each tip marker, ray-cast as the renderer's ground truth (render.occlusion)."""
    import dataclasses

    from glovedrv.render.occlusion import marker_hits
    from glovedrv.render.scene import project_scene, wrist_arrays
    from glovedrv.render.silhouette import SilhouettePrims, silhouette_prims

    n = len(angles_deg)
    lens = sc.lens_for(size)
    rot, pos = wrist_arrays(wrists, n)
    scene = project_scene(sc.model, sc.prep(angles_deg), rot, pos, lens)
    prims = silhouette_prims(sc.model, scene, True)
    names = [f.name for f in dataclasses.fields(scene)]
    half_z = sc.model.back_z_mm - sc.model.thickness_mm / 2
    out = np.zeros((n, 5))
    for i in range(n):
        one = dataclasses.replace(scene, **{f: getattr(scene, f)[i:i + 1] for f in names})
        p1 = SilhouettePrims([prims.palm[i]], [prims.palm_faces[i]], prims.quads[i:i + 1], prims.quad_ok[i:i + 1],
                             prims.centres[i:i + 1], prims.radii[i:i + 1], prims.disc_ok[i:i + 1])
        for f, hit in enumerate(marker_hits(sc.model, one, p1, lens, bool(one.camera_in_hand_z[0] > half_z))):
            if hit is not None and hit.total:
                out[i, f] = np.count_nonzero(hit.visible) / hit.total
    return out


def hidden_curve(flex_pct: Arr, visible_share: Arr) -> Arr:
    """(5, G) P(tip hidden) at :data:`HIDDEN_GRID_PCT` from (M, 5) flexion % and visible shares: the samples
    binned to the nearest grid point, with a uniform Beta(1, 1) prior per bin (an empty bin says 0.5)."""
    g = len(HIDDEN_GRID_PCT)
    step = HIDDEN_GRID_PCT[1] - HIDDEN_GRID_PCT[0]
    b = np.clip(np.rint(flex_pct / step).astype(int), 0, g - 1)  # (M, 5)
    hid = visible_share < VISIBLE_FRACTION
    out = np.empty((5, g))
    for r in range(5):
        n = np.bincount(b[:, r], minlength=g)
        h = np.bincount(b[:, r], weights=hid[:, r].astype(float), minlength=g)
        out[r] = (h + 1.0) / (n + 2.0)
    return out
