"""Joint limits (Table 2.2, eq. 2.1) and synergies (docs/method.md §2), vectorised.

All functions take and return degrees; ``angles`` is (5, 4) or (N, 5, 4) in
CONVENTIONS order.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from glovedrv.joints import CM_PALMAR, CM_RADIAL, DIP, FINGERS, JOINTS, MP_ABD, MP_FLEX, PIP, T_IP, T_MP, AnglesDeg
from glovedrv.profile.models import HandProfile

Arr = npt.NDArray[np.float64]


def limit_arrays(prof: HandProfile) -> tuple[Arr, Arr]:
    """(lo, hi), each (5, 4) degrees, from ``limits_deg``."""
    lo = np.zeros((5, 4))
    hi = np.zeros((5, 4))
    for i, f in enumerate(FINGERS):
        lim = getattr(prof.limits_deg, f)
        for k, j in enumerate(JOINTS[f]):
            lo[i, k], hi[i, k] = getattr(lim, j)
    return lo, hi


def abduction_bounds(mp_flex: npt.ArrayLike, lo: npt.ArrayLike, hi: npt.ArrayLike,
                     start_deg: float, slope: float) -> tuple[Arr, Arr]:
    """eq. 2.1 generalised: both abduction bounds move inward by slope * (mp_flex - start)."""
    shrink = slope * np.maximum(np.asarray(mp_flex, dtype=float) - start_deg, 0.0)
    lo2 = np.asarray(lo, dtype=float) + shrink
    hi2 = np.asarray(hi, dtype=float) - shrink
    mid = 0.5 * (np.asarray(lo, dtype=float) + np.asarray(hi, dtype=float))
    crossed = lo2 > hi2
    return np.where(crossed, mid, lo2), np.where(crossed, mid, hi2)


def clamp(angles: AnglesDeg, prof: HandProfile) -> AnglesDeg:
    """Clamp every joint to its range, then MP abduction by eq. 2.1. NaN stays NaN."""
    a = np.array(angles, dtype=float, copy=True)
    lo, hi = limit_arrays(prof)
    a = np.clip(a, lo, hi)
    n = prof.abduction_narrowing
    alo, ahi = abduction_bounds(a[..., 1:, MP_FLEX], lo[1:, MP_ABD], hi[1:, MP_ABD], n.start_deg, n.slope)
    a[..., 1:, MP_ABD] = np.clip(a[..., 1:, MP_ABD], alo, ahi)
    return a


def poly(coeffs: list[float] | Arr, x: npt.ArrayLike) -> Arr:
    """Evaluate coefficients highest power first, without a constant for 3-term cubics.

    ``[a, b, c]`` means a x^3 + b x^2 + c x; ``[a, b, c, d]`` adds + d.
    """
    x = np.asarray(x, dtype=float)
    c = list(coeffs)
    if len(c) == 3:
        c = [*c, 0.0]
    return ((c[0] * x + c[1]) * x + c[2]) * x + c[3]


def mp_from_pip(prof: HandProfile, pip: npt.ArrayLike) -> Arr:
    """eq. 3.3, clamped to the MP flexion range of the index finger's limits."""
    lo, hi = prof.limits_deg.index.mp_flex
    return np.clip(poly(prof.synergies.mp_from_pip, pip), lo, hi)


def dip_ratios(prof: HandProfile) -> Arr:
    """(4,) DIP / PIP of each long finger: its ``coupling.<finger>.dip_from_pip``, else ``synergies.dip_per_pip``."""
    k = prof.synergies.dip_per_pip
    return np.array([c.dip_from_pip if (c := getattr(prof.coupling, f)) is not None else k for f in FINGERS[1:]])


def mp_from_pip_fingers(prof: HandProfile, pip: npt.ArrayLike) -> Arr:
    """MP flexion of each long finger from its PIP, ``pip`` (..., 4): a finger with a ``coupling`` entry
    uses MP = mp_from_pip * PIP clamped to its own MP range; the others :func:`mp_from_pip` (eq. 3.3)."""
    p = np.asarray(pip, dtype=float)
    out = mp_from_pip(prof, p)
    for j, f in enumerate(FINGERS[1:]):
        c = getattr(prof.coupling, f)
        if c is not None:
            lo, hi = getattr(prof.limits_deg, f).mp_flex
            out[..., j] = np.clip(c.mp_from_pip * p[..., j], lo, hi)
    return out


def thumb_mp_from_cm(prof: HandProfile, cm_palmar: npt.ArrayLike) -> Arr:
    """eq. 4.6, clamped to the thumb MP range."""
    lo, hi = prof.limits_deg.thumb.mp
    return np.clip(poly(prof.synergies.thumb_mp_from_cm, cm_palmar), lo, hi)


def thumb_radial_from_total(prof: HandProfile, total: npt.ArrayLike) -> Arr:
    """eq. 4.8, clamped to the CM radial range."""
    lo, hi = prof.limits_deg.thumb.cm_radial
    return np.clip(poly(prof.synergies.thumb_radial_from_total, total), lo, hi)


def fill_synergies(angles: AnglesDeg, prof: HandProfile) -> AnglesDeg:
    """Where DIP / thumb IP are NaN, take them from PIP / thumb MP (eq. 2.2, 2.3; per-finger :func:`dip_ratios`)."""
    a = np.array(angles, dtype=float, copy=True)
    s = prof.synergies
    dip = a[..., 1:, DIP]
    a[..., 1:, DIP] = np.where(np.isnan(dip), dip_ratios(prof) * a[..., 1:, PIP], dip)
    ip = a[..., 0, T_IP]
    a[..., 0, T_IP] = np.where(np.isnan(ip), s.ip_per_mp * a[..., 0, T_MP], ip)
    return a


def thumb_total_deg(angles: AnglesDeg) -> Arr:
    """Thumb total angle T = IP + MP + CM palmar (CM radial excluded), §8."""
    a = np.asarray(angles, dtype=float)
    return a[..., 0, T_IP] + a[..., 0, T_MP] + a[..., 0, CM_PALMAR]


def finger_flexion_pct(angles: AnglesDeg, prof: HandProfile) -> Arr:
    """Per long finger (..., 4): (DIP + PIP + MP) / (sum of their range maxima) * 100, §7."""
    a = np.asarray(angles, dtype=float)
    _, hi = limit_arrays(prof)
    full = hi[1:, DIP] + hi[1:, PIP] + hi[1:, MP_FLEX]
    return (a[..., 1:, DIP] + a[..., 1:, PIP] + a[..., 1:, MP_FLEX]) / full * 100.0


def total_flexion_pt(angles: AnglesDeg, prof: HandProfile) -> Arr:
    """Four-finger total flexion TF, 0..400 pt (§7)."""
    return finger_flexion_pct(angles, prof).sum(axis=-1)


def grasp_pose(prof: HandProfile, pip: npt.ArrayLike, thumb_cm: npt.ArrayLike, abd: npt.ArrayLike = 0.0) -> AnglesDeg:
    """A pose on the grasp synergies: per-finger PIP (scalar or (4,)), thumb CM palmar.

    Returns (..., 5, 4) degrees, clamped.
    """
    pip = np.asarray(pip, dtype=float)
    thumb_cm = np.asarray(thumb_cm, dtype=float)
    shape = np.broadcast_shapes(pip.shape[:-1] if pip.ndim and pip.shape[-1] == 4 else pip.shape, thumb_cm.shape)
    a = np.zeros((*shape, 5, 4))
    p4 = np.broadcast_to(pip if (pip.ndim and pip.shape[-1] == 4) else pip[..., None], (*shape, 4))
    a[..., 1:, PIP] = p4
    a[..., 1:, DIP] = dip_ratios(prof) * p4
    a[..., 1:, MP_FLEX] = mp_from_pip_fingers(prof, p4)
    a[..., 1:, MP_ABD] = abd
    mp = thumb_mp_from_cm(prof, thumb_cm)
    a[..., 0, CM_PALMAR] = thumb_cm
    a[..., 0, T_MP] = mp
    a[..., 0, T_IP] = prof.synergies.ip_per_mp * mp
    a[..., 0, CM_RADIAL] = thumb_radial_from_total(prof, thumb_total_deg(a))
    return clamp(a, prof)
