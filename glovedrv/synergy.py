"""Synergies: the couplings between joints (docs/method.md), vectorised; joint limits are in :mod:`glovedrv.limits`.

All functions take and return degrees; ``angles`` is (5, 4) or (N, 5, 4) in
the standard joint order.

The thumb's synergy is one type, :class:`ThumbSynergy`: MP from CM palmar (eq. 4.6,
:meth:`ThumbSynergy.mp`, with a plain-float form :meth:`ThumbSynergy.mp1`), IP = k MP
(eq. 2.3) and CM radial from the total angle T (eq. 4.8) through
:class:`glovedrv.limits.JointLimits`; :func:`thumb_from_total` inverts T = IP + MP + CM
palmar (the cubic (1 + k)(a CM^3 + b CM^2 + c CM) + CM - T = 0, eq. 4.7) for the
hidden thumb (§9). :func:`thumb_mp_from_cm` is :meth:`ThumbSynergy.mp` of a profile.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
    """eq. 4.6, clamped to the thumb MP range (:meth:`ThumbSynergy.mp`)."""
    return ThumbSynergy.from_profile(prof).mp(cm_palmar)


def thumb_radial_from_total(prof: HandProfile, total: npt.ArrayLike) -> Arr:
    """eq. 4.8, clamped to the CM radial range (:meth:`glovedrv.limits.JointLimits.thumb_radial`)."""
    return JointLimits.from_profile(prof).thumb_radial(total)


# ---------------------------------------------------------------- the thumb: eq. 4.6 - 4.8

def real_cubic_roots(a: float, b: float, c: float, d: float) -> list[float]:
    """Real roots of a x^3 + b x^2 + c x + d (closed form; degrades to quadratic / linear)."""
    if abs(a) < 1e-14:
        if abs(b) < 1e-14:
            return [] if abs(c) < 1e-14 else [-d / c]
        disc = c * c - 4 * b * d
        if disc < 0:
            return []
        r = math.sqrt(disc)
        return sorted({(-c - r) / (2 * b), (-c + r) / (2 * b)})
    b, c, d = b / a, c / a, d / a
    p = c - b * b / 3.0
    q = 2 * b ** 3 / 27.0 - b * c / 3.0 + d
    shift = -b / 3.0
    disc = (q / 2.0) ** 2 + (p / 3.0) ** 3
    if disc > 1e-15:
        s = math.sqrt(disc)
        return [math.copysign(abs(-q / 2 + s) ** (1 / 3), -q / 2 + s)
                + math.copysign(abs(-q / 2 - s) ** (1 / 3), -q / 2 - s) + shift]
    if abs(p) < 1e-14:
        return [shift]
    r = 2.0 * math.sqrt(-p / 3.0)
    arg = max(-1.0, min(1.0, 3.0 * q / (p * r)))
    phi = math.acos(arg) / 3.0
    return sorted(r * math.cos(phi - 2 * math.pi * k / 3) + shift for k in range(3))


@dataclass(frozen=True)
class ThumbSynergy:
    """The thumb's synergy from a profile: eq. 4.6's cubic and the profile's :class:`JointLimits` (the thumb's
    ranges, eq. 2.3's k and eq. 4.8's cubic live there); degrees."""

    mp_cubic: tuple[float, float, float]  # eq. 4.6 [a, b, c]
    limits: JointLimits

    @classmethod
    def from_profile(cls, prof: HandProfile) -> ThumbSynergy:
        a, b, c = prof.synergies.thumb_mp_from_cm
        return cls((float(a), float(b), float(c)), JointLimits.from_profile(prof))

    @property
    def lo(self) -> Arr:
        """(4,) the thumb's joint lower limits."""
        return self.limits.lo[0]

    @property
    def hi(self) -> Arr:
        """(4,) the thumb's joint upper limits."""
        return self.limits.hi[0]

    @property
    def k_ip(self) -> float:
        """eq. 2.3: IP = k MP."""
        return self.limits.ip_per_mp

    @property
    def radial_cubic(self) -> tuple[float, ...]:
        """eq. 4.8 [a, b, c, d] of T."""
        return self.limits.thumb_radial_cubic

    def mp(self, cm: npt.ArrayLike) -> Arr:
        """eq. 4.6: MP from CM palmar, within the MP range."""
        return self.limits.clip_joint(0, T_MP, poly(list(self.mp_cubic), cm))

    def total(self, cm: npt.ArrayLike) -> Arr:
        """T on the synergy as a function of CM palmar (with the clamps; IP = k MP, :meth:`JointLimits.thumb_ip`)."""
        mp = self.mp(cm)
        return np.asarray(cm, dtype=float) + mp + self.limits.thumb_ip(mp)

    def mp1(self, cm: float) -> float:
        """Scalar :meth:`mp` (the per-frame paths)."""
        a, b, c = self.mp_cubic
        return self.limits.clip_joint1(0, T_MP, ((a * cm + b) * cm + c) * cm)

    def total1(self, cm: float) -> float:
        """Scalar :meth:`total`."""
        mp = self.mp1(cm)
        return cm + mp + self.limits.thumb_ip1(mp)

    def cm_from_total(self, total: float) -> float:
        """Solve eq. 4.7 for CM palmar in its range; T outside the reachable span is clamped."""
        a, b, c = self.mp_cubic
        k1 = 1.0 + self.k_ip
        lo, hi = float(self.lo[CM_PALMAR]), float(self.hi[CM_PALMAR])
        t_lo, t_hi = self.total1(lo), self.total1(hi)
        t = min(max(float(total), min(t_lo, t_hi)), max(t_lo, t_hi))
        roots = [r for r in real_cubic_roots(k1 * a, k1 * b, k1 * c + 1.0, -t) if lo - 1e-6 <= r <= hi + 1e-6]
        for r in roots:
            r = min(max(r, lo), hi)
            if abs(self.total1(r) - t) < 0.25:  # the clamps of MP / IP did not bite
                return r
        tg, grid = self._inverse_grid()  # clamps bite: invert the monotone total numerically
        return float(np.interp(t, tg, grid))

    def _inverse_grid(self) -> tuple[Arr, Arr]:
        """(T, CM) on a 0.1-degree CM grid, sorted by T (built once)."""
        cached = self.__dict__.get("_inv_grid")
        if cached is None:
            grid = np.linspace(float(self.lo[CM_PALMAR]), float(self.hi[CM_PALMAR]), 901)
            tg = self.total(grid)
            order = np.argsort(tg)
            cached = (tg[order], grid[order])
            object.__setattr__(self, "_inv_grid", cached)
        return cached


def thumb_from_total(syn: ThumbSynergy, total_deg: float) -> Arr:
    """§9: thumb joints (4,) deg [cm_palmar, cm_radial, mp, ip] from the thumb total angle T."""
    cm = syn.cm_from_total(total_deg)
    mp = syn.mp1(cm)
    lim = syn.limits
    ip = lim.thumb_ip1(mp)
    return np.array([cm, lim.thumb_radial1(cm + mp + ip), mp, ip])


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
