"""Synergies: the couplings between joints (docs/method.md), vectorised; joint limits are in :mod:`glovedrv.limits`.

All functions take and return degrees; ``angles`` is (5, 4) or (N, 5, 4) in
the standard joint order.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from glovedrv.joints import CM_PALMAR, CM_RADIAL, DIP, FINGERS, MP_ABD, MP_FLEX, PIP, T_IP, T_MP, AnglesDeg
from glovedrv.limits import JointLimits, clamp, limit_arrays
from glovedrv.profile.models import HandProfile

Arr = npt.NDArray[np.float64]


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
    return np.array([c.dip_from_pip if (c := getattr(prof.coupling, f)) is not None and c.dip_from_pip is not None
                     else k for f in FINGERS[1:]])


def own_dip_ratios(prof: HandProfile) -> tuple[bool, bool, bool, bool]:
    """Whether each long finger's ``coupling`` gives its own ``dip_from_pip`` (else the shared ratio)."""
    return tuple((c := getattr(prof.coupling, f)) is not None and c.dip_from_pip is not None  # type: ignore[return-value]
                 for f in FINGERS[1:])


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
    """eq. 4.8, clamped to the CM radial range (:meth:`glovedrv.limits.JointLimits.thumb_radial`)."""
    return JointLimits.from_profile(prof).thumb_radial(total)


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
