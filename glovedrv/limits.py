"""Joint limits and abduction narrowing: the one home of the rule every estimate obeys.

A hand profile gives each joint a range (``limits_deg``) and narrows the long fingers' MP abduction
range as the MP flexes (``abduction_narrowing``, eq. 2.1 of docs/method.md): past ``start_deg`` of MP
flexion both abduction bounds move inward by ``slope`` degrees per degree, never past the range's
centre. :class:`JointLimits` holds both for one profile, as (5, 4) arrays in FINGERS x joint order
(thumb: cm_palmar, cm_radial, mp, ip; long fingers: mp_flex, mp_abd, pip, dip), and clamps whole
hands, single fingers, or rows of several fingers.

The thumb's IK clamps its candidates with the thumb's couplings as well (:meth:`JointLimits.clamp_thumb`):
IP follows MP (eq. 2.3, ``synergies.ip_per_mp``) and, when the solver does not solve the radial angle,
CM radial follows the thumb's total angle (eq. 4.8, ``synergies.thumb_radial_from_total``); each coupled
joint is clipped to its own range.

What happens to a joint that is not a finite number is the caller's choice (``nonfinite``):

- ``"centre"`` (default): NaN and inf become the range centre -- nothing non-finite is emitted;
- ``"lower"``: NaN becomes the lower limit, inf the nearer bound (the estimate's assembly);
- ``"keep"``: NaN stays NaN (a marker of "not set" that a later step fills), inf the nearer bound.

In the frame's path the combiner's answers are clamped once, where they become an estimate
(:meth:`glovedrv.pipeline.EstimationPipeline.estimate_features`); strategies and solvers clamp only
their own intermediate candidates, and the output stage (:class:`glovedrv.temporal.hold.OutputStage`)
applies the same limits once more after its filter, which can leave the narrowed abduction range.
Strategies searching candidates along flexion keep them within the ranges alone (:meth:`JointLimits.clip_ranges`,
:meth:`JointLimits.clip_joint`) and leave eq. 2.1 to that one clamp.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import numpy.typing as npt

from glovedrv.joints import CM_PALMAR, CM_RADIAL, FINGERS, JOINTS, MP_ABD, MP_FLEX, T_IP, T_MP, AnglesDeg
from glovedrv.profile.models import HandProfile

Arr = npt.NDArray[np.float64]
NonFinite = Literal["centre", "lower", "keep"]


def limit_arrays(prof: HandProfile) -> tuple[Arr, Arr]:
    """(lo, hi), each (5, 4) degrees, from the profile's ``limits_deg``."""
    lo = np.zeros((5, 4))
    hi = np.zeros((5, 4))
    for i, f in enumerate(FINGERS):
        lim = getattr(prof.limits_deg, f)
        for k, j in enumerate(JOINTS[f]):
            lo[i, k], hi[i, k] = getattr(lim, j)
    return lo, hi


class JointLimits:
    """One profile's joint ranges and abduction narrowing (see the module docstring)."""

    def __init__(self, lo: Arr, hi: Arr, narrow_start_deg: float, narrow_slope: float, ip_per_mp: float = 0.0,
                 thumb_radial_cubic: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)) -> None:
        self.lo, self.hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)  # (5, 4) each
        self.mid = 0.5 * (self.lo + self.hi)
        self.narrow_start = float(narrow_start_deg)
        self.narrow_slope = float(narrow_slope)
        self.ip_per_mp = float(ip_per_mp)  # eq. 2.3
        self.thumb_radial_cubic = tuple(float(c) for c in thumb_radial_cubic)  # eq. 4.8 [a, b, c, d] of T
        # plain-float copies for the per-frame paths (a few fingers: numpy's per-call cost dominates)
        self._lo_abd, self._hi_abd, self._mid_abd = (v[:, MP_ABD].tolist() for v in (self.lo, self.hi, self.mid))
        self._lo_l, self._hi_l, self._mid_l = self.lo.tolist(), self.hi.tolist(), self.mid.tolist()

    @classmethod
    def from_profile(cls, prof: HandProfile) -> JointLimits:
        lo, hi = limit_arrays(prof)
        n, syn = prof.abduction_narrowing, prof.synergies
        ra, rb, rc, rd = syn.thumb_radial_from_total
        return cls(lo, hi, n.start_deg, n.slope, syn.ip_per_mp, (ra, rb, rc, rd))

    # ---------------------------------------------------------------- the rule

    def abduction_bounds(self, rows: npt.ArrayLike, mp_flex_deg: npt.ArrayLike) -> tuple[Arr, Arr]:
        """eq. 2.1: the MP abduction bounds (deg) of long fingers ``rows`` (1..4) at MP flexion ``mp_flex_deg``."""
        r = np.asarray(rows, dtype=np.intp)
        shrink = self.narrow_slope * np.maximum(np.asarray(mp_flex_deg, dtype=float) - self.narrow_start, 0.0)
        mid = self.mid[r, MP_ABD]
        return np.minimum(self.lo[r, MP_ABD] + shrink, mid), np.maximum(self.hi[r, MP_ABD] - shrink, mid)

    def abduction_bounds1(self, row: int, mp_flex_deg: float) -> tuple[float, float]:
        """:meth:`abduction_bounds` of one long finger ``row`` (1..4) on plain floats (the same arithmetic)."""
        shrink = self.narrow_slope * max(mp_flex_deg - self.narrow_start, 0.0)
        mid = self._mid_abd[row]
        return min(self._lo_abd[row] + shrink, mid), max(self._hi_abd[row] - shrink, mid)

    def _narrow(self, a: Arr, lo_abd: Arr, hi_abd: Arr, mid_abd: Arr) -> None:
        """eq. 2.1 in place on (..., 4) long-finger rows."""
        shrink = self.narrow_slope * np.maximum(a[..., MP_FLEX] - self.narrow_start, 0.0)
        alo = np.minimum(lo_abd + shrink, mid_abd)
        ahi = np.maximum(hi_abd - shrink, mid_abd)
        a[..., MP_ABD] = np.minimum(np.maximum(a[..., MP_ABD], alo), ahi)

    def _finite(self, a: Arr, lo: Arr, mid: Arr, nonfinite: NonFinite) -> Arr:
        if nonfinite == "centre":
            return a if np.isfinite(a).all() else np.where(np.isfinite(a), a, mid)
        if nonfinite == "lower":
            return np.where(np.isnan(a), lo, a)
        return a

    # ---------------------------------------------------------------- clamping

    def clamp(self, angles_deg: AnglesDeg, nonfinite: NonFinite = "centre") -> AnglesDeg:
        """Clamp a (..., 5, 4) array (a new array) to the ranges and eq. 2.1."""
        a = np.asarray(angles_deg, dtype=float)
        if a.shape == (5, 4) and nonfinite == "centre":
            return self._clamp_hand(a)
        a = self._finite(a, self.lo, self.mid, nonfinite)
        a = np.minimum(np.maximum(a, self.lo), self.hi) if nonfinite != "keep" else np.clip(a, self.lo, self.hi)
        sub = a[..., 1:, :]
        self._narrow(sub, self.lo[1:, MP_ABD], self.hi[1:, MP_ABD], self.mid[1:, MP_ABD])
        a[..., 1:, :] = sub
        return a

    def _clamp_hand(self, a: Arr) -> Arr:
        """:meth:`clamp` of one (5, 4) hand with fewer numpy calls: eq. 2.1 on plain floats."""
        if not np.isfinite(a).all():
            a = np.where(np.isfinite(a), a, self.mid)
        a = np.minimum(np.maximum(a, self.lo), self.hi)
        rows = a.tolist()
        for r in range(1, 5):
            mp = rows[r][MP_FLEX]
            if mp > self.narrow_start:  # below the start the range is not narrowed (and a is already within it)
                alo, ahi = self.abduction_bounds1(r, mp)
                v = rows[r][MP_ABD]
                c = min(max(v, alo), ahi)
                if c != v:
                    a[r, MP_ABD] = c
        return a

    def clamp_rows(self, rows: list[list[float]], nonfinite: NonFinite = "lower") -> list[list[float]]:
        """:meth:`clamp` of five rows of four plain floats (the estimate's assembly; the same arithmetic)."""
        out = []
        for i, (r, lo, hi) in enumerate(zip(rows, self._lo_l, self._hi_l, strict=True)):
            if len(r) != 4:
                raise ValueError(f"finger {FINGERS[i]}: expected 4 angles, got {len(r)}")
            if nonfinite == "centre":
                r = [x if math.isfinite(x) else m for x, m in zip(r, self._mid_l[i], strict=True)]
            elif nonfinite == "lower":
                r = [lw if x != x else x for x, lw in zip(r, lo, strict=True)]
            row = [h if x > h else (lw if x < lw else x) for x, lw, h in zip(r, lo, hi, strict=True)]
            if i:
                alo, ahi = self.abduction_bounds1(i, row[MP_FLEX])
                x = row[MP_ABD]
                row[MP_ABD] = ahi if x > ahi else (alo if x < alo else x)
            out.append(row)
        return out

    def clamp_finger(self, row: int, angles_deg: Arr, nonfinite: NonFinite = "centre") -> Arr:
        """Clamp (..., 4) angles of finger ``row`` (0 thumb .. 4 little) to its ranges and eq. 2.1."""
        a = np.asarray(angles_deg, dtype=float)
        if a.shape == (4,) and nonfinite == "centre":
            return self._clamp_one(row, a.tolist())
        a = self._finite(a, self.lo[row], self.mid[row], nonfinite)
        a = np.clip(a, self.lo[row], self.hi[row]) if nonfinite == "keep" else \
            np.minimum(np.maximum(a, self.lo[row]), self.hi[row])
        if row > 0:
            self._narrow(a, self.lo[row, MP_ABD], self.hi[row, MP_ABD], self.mid[row, MP_ABD])
        return a

    def _clamp_one(self, row: int, v: list[float]) -> Arr:
        """:meth:`clamp_finger` of one (4,) pose on plain floats (the same arithmetic)."""
        lo, hi, mid = self._lo_l[row], self._hi_l[row], self._mid_l[row]
        out = [min(max(x if math.isfinite(x) else mid[c], lo[c]), hi[c]) for c, x in enumerate(v)]
        if row > 0:
            alo, ahi = self.abduction_bounds1(row, out[MP_FLEX])
            out[MP_ABD] = min(max(out[MP_ABD], alo), ahi)
        return np.array(out)

    def clip_ranges(self, row: int, angles_deg: npt.ArrayLike) -> Arr:
        """(..., 4) angles of finger ``row`` (a new array) within its joints' ranges only, without eq. 2.1 (NaN
        stays NaN): for candidates searched along flexion, whose narrowing the one clamp of the frame applies."""
        return np.clip(angles_deg, self.lo[row], self.hi[row])

    def clip_joint(self, row: int, joint: int, values_deg: npt.ArrayLike) -> Arr:
        """Values of one joint (column ``joint`` of finger ``row``) within that joint's range (NaN stays NaN)."""
        return np.clip(values_deg, self.lo[row, joint], self.hi[row, joint])

    def clip_joint1(self, row: int, joint: int, value_deg: float) -> float:
        """:meth:`clip_joint` of one plain float (the per-frame paths; the same arithmetic)."""
        return min(max(value_deg, self._lo_l[row][joint]), self._hi_l[row][joint])

    def clamp_fingers(self, rows: npt.ArrayLike, angles_deg: Arr) -> Arr:
        """Clamp (F, 4) angles of long fingers ``rows`` (F,) (1..4, one per line) to their ranges and eq. 2.1;
        NaN stays NaN (the IK kernels)."""
        r = np.asarray(rows, dtype=np.intp)
        a = np.clip(angles_deg, self.lo[r], self.hi[r])
        alo, ahi = self.abduction_bounds(r, a[:, MP_FLEX])
        a[:, MP_ABD] = np.clip(a[:, MP_ABD], alo, ahi)
        return a

    # ---------------------------------------------------------------- the thumb's couplings

    def thumb_ip(self, mp_deg: npt.ArrayLike) -> Arr:
        """eq. 2.3: the thumb's IP = k MP (``synergies.ip_per_mp``), within the IP range; degrees."""
        return np.clip(self.ip_per_mp * np.asarray(mp_deg, dtype=float), self.lo[0, T_IP], self.hi[0, T_IP])

    def thumb_radial(self, total_deg: npt.ArrayLike) -> Arr:
        """eq. 4.8: CM radial from the thumb's total angle T = CM palmar + MP + IP, within its range; degrees."""
        ra, rb, rc, rd = self.thumb_radial_cubic
        t = np.asarray(total_deg, dtype=float)
        return np.clip(((ra * t + rb) * t + rc) * t + rd, self.lo[0, CM_RADIAL], self.hi[0, CM_RADIAL])

    def thumb_ip1(self, mp_deg: float) -> float:
        """:meth:`thumb_ip` on a plain float (the per-frame paths; the same arithmetic)."""
        ip = self.ip_per_mp * mp_deg
        lo, hi = self._lo_l[0][T_IP], self._hi_l[0][T_IP]
        return hi if ip > hi else (lo if ip < lo else ip)

    def thumb_radial1(self, total_deg: float) -> float:
        """:meth:`thumb_radial` on a plain float (the same arithmetic)."""
        ra, rb, rc, rd = self.thumb_radial_cubic
        t = total_deg
        r = ((ra * t + rb) * t + rc) * t + rd
        lo, hi = self._lo_l[0][CM_RADIAL], self._hi_l[0][CM_RADIAL]
        return hi if r > hi else (lo if r < lo else r)

    def clamp_thumb(self, angles_deg: Arr, radial_from_total: bool = False) -> Arr:
        """Clamp (..., 4) thumb angles (a new array) to their ranges, then couple them (module docstring):
        IP = k MP (:meth:`thumb_ip`), and with ``radial_from_total`` CM radial from T (:meth:`thumb_radial`)."""
        a = np.clip(angles_deg, self.lo[0], self.hi[0])
        a[..., T_IP] = self.thumb_ip(a[..., T_MP])
        if radial_from_total:
            a[..., CM_RADIAL] = self.thumb_radial(a[..., CM_PALMAR] + a[..., T_MP] + a[..., T_IP])
        return a

    def clamp_thumb1(self, a: list[float], radial_from_total: bool = False) -> list[float]:
        """:meth:`clamp_thumb` of one thumb's four plain floats, in place (returns ``a``; the same arithmetic)."""
        lo, hi = self._lo_l[0], self._hi_l[0]
        for j in range(4):
            x = a[j]
            a[j] = hi[j] if x > hi[j] else (lo[j] if x < lo[j] else x)
        a[T_IP] = self.thumb_ip1(a[T_MP])
        if radial_from_total:
            a[CM_RADIAL] = self.thumb_radial1(a[CM_PALMAR] + a[T_MP] + a[T_IP])
        return a

def clamp(angles_deg: AnglesDeg, prof: HandProfile, nonfinite: NonFinite = "keep") -> AnglesDeg:
    """``JointLimits.from_profile(prof).clamp(angles_deg, nonfinite)``, for one-off use (NaN stays NaN)."""
    return JointLimits.from_profile(prof).clamp(np.array(angles_deg, dtype=float, copy=True), nonfinite)
