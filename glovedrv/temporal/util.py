"""Small helpers shared by the temporal strategies: fast clamping, one-finger forward kinematics, a
one-hand forward kinematics with few numpy calls (:class:`HandFk`), and a cheap :func:`fast_replace` for
the per-frame value objects."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from glovedrv.joints import MP_ABD, MP_FLEX, AnglesDeg
from glovedrv.kinematics import HandGeometry
from glovedrv.profile.models import HandProfile
from glovedrv.synergy import limit_arrays

Arr = npt.NDArray[np.float64]
T = TypeVar("T")

_PLAIN: dict[type, frozenset[str] | None] = {}


def _plain_fields(cls: type) -> frozenset[str] | None:
    """The init fields of a dataclass that :func:`fast_replace` may copy, or None (use dataclasses.replace)."""
    got = _PLAIN.get(cls, False)
    if got is False:
        ok = dataclasses.is_dataclass(cls) and not hasattr(cls, "__post_init__") and "__slots__" not in cls.__dict__
        if ok:  # fields() leaves out InitVar pseudo-fields, __dataclass_fields__ does not
            fields = dataclasses.fields(cls)
            ok = all(f.init for f in fields) and len(fields) == len(cls.__dataclass_fields__)  # type: ignore[attr-defined]
        got = _PLAIN[cls] = frozenset(f.name for f in dataclasses.fields(cls)) if ok else None
    return got  # type: ignore[return-value]


def fast_replace(obj: T, **changes: Any) -> T:
    """``dataclasses.replace(obj, **changes)`` without its per-call introspection (~1 us instead of 2-4 us).

    Only for plain dataclasses (no ``__post_init__``, no ``__slots__``, no init=False / InitVar fields),
    where replace amounts to a copy of the instance dict; anything else goes through ``dataclasses.replace``.
    """
    names = _plain_fields(type(obj))
    if names is None or not names.issuperset(changes):
        return dataclasses.replace(obj, **changes)  # type: ignore[type-var]
    new = object.__new__(type(obj))
    d = new.__dict__
    d.update(obj.__dict__)
    d.update(changes)
    return new


class Limits:
    """A profile's joint limits as arrays, for clamping whole hands or single fingers quickly."""

    def __init__(self, prof: HandProfile) -> None:
        self.lo, self.hi = limit_arrays(prof)  # (5, 4) each
        self.mid = 0.5 * (self.lo + self.hi)
        self.narrow_start = prof.abduction_narrowing.start_deg
        self.narrow_slope = prof.abduction_narrowing.slope
        self._lo_abd, self._hi_abd, self._mid_abd = (v[:, MP_ABD].tolist() for v in (self.lo, self.hi, self.mid))
        self._lo_l, self._hi_l, self._mid_l = self.lo.tolist(), self.hi.tolist(), self.mid.tolist()

    def _narrow(self, a: Arr, lo_abd: Arr, hi_abd: Arr, mid_abd: Arr) -> None:
        """eq. 2.1 in place on (..., 4) long-finger rows (same rule as synergy.abduction_bounds)."""
        shrink = self.narrow_slope * np.maximum(a[..., MP_FLEX] - self.narrow_start, 0.0)
        alo = np.minimum(lo_abd + shrink, mid_abd)
        ahi = np.maximum(hi_abd - shrink, mid_abd)
        a[..., MP_ABD] = np.minimum(np.maximum(a[..., MP_ABD], alo), ahi)

    def clamp_finger(self, row: int, angles_deg: Arr) -> Arr:
        """Clamp (..., 4) angles of finger ``row`` to its ranges and eq. 2.1; NaN / inf become the range centre."""
        a = np.asarray(angles_deg, dtype=float)
        if a.shape == (4,):
            return self._clamp_one(row, a.tolist())
        a = np.where(np.isfinite(a), a, self.mid[row])
        a = np.minimum(np.maximum(a, self.lo[row]), self.hi[row])
        if row > 0:
            self._narrow(a, self.lo[row, MP_ABD], self.hi[row, MP_ABD], self.mid[row, MP_ABD])
        return a

    def _clamp_one(self, row: int, v: list[float]) -> Arr:
        """:meth:`clamp_finger` of one (4,) pose on plain floats (the same arithmetic)."""
        lo, hi, mid = self._lo_l[row], self._hi_l[row], self._mid_l[row]
        out = [min(max(x if math.isfinite(x) else mid[c], lo[c]), hi[c]) for c, x in enumerate(v)]
        if row > 0:
            shrink = self.narrow_slope * max(out[MP_FLEX] - self.narrow_start, 0.0)
            alo = min(lo[MP_ABD] + shrink, mid[MP_ABD])
            ahi = max(hi[MP_ABD] - shrink, mid[MP_ABD])
            out[MP_ABD] = min(max(out[MP_ABD], alo), ahi)
        return np.array(out)

    def clamp(self, angles_deg: AnglesDeg) -> AnglesDeg:
        """Clamp a (..., 5, 4) array; NaN or inf become the range centre (never emitted)."""
        a = np.asarray(angles_deg, dtype=float)
        if a.shape == (5, 4):
            return self._clamp_hand(a)
        a = np.where(np.isfinite(a), a, self.mid)
        a = np.minimum(np.maximum(a, self.lo), self.hi)
        sub = a[..., 1:, :]
        self._narrow(sub, self.lo[1:, MP_ABD], self.hi[1:, MP_ABD], self.mid[1:, MP_ABD])
        a[..., 1:, :] = sub
        return a

    def _clamp_hand(self, a: Arr) -> Arr:
        """:meth:`clamp` of one (5, 4) hand (the per-frame case): the same values with fewer numpy calls,
        eq. 2.1 on plain floats (four fingers)."""
        if not np.isfinite(a).all():
            a = np.where(np.isfinite(a), a, self.mid)
        a = np.minimum(np.maximum(a, self.lo), self.hi)
        start, slope = self.narrow_start, self.narrow_slope
        rows = a.tolist()
        for r in range(1, 5):
            mp = rows[r][MP_FLEX]
            if mp > start:  # below the start the range is not narrowed (and a is already within it)
                shrink = slope * (mp - start)
                mid = self._mid_abd[r]
                alo = min(self._lo_abd[r] + shrink, mid)
                ahi = max(self._hi_abd[r] - shrink, mid)
                v = rows[r][MP_ABD]
                c = min(max(v, alo), ahi)
                if c != v:
                    a[r, MP_ABD] = c
        return a

def finger_points(geom: HandGeometry, row: int, angles_deg: Arr) -> Arr:
    """One finger's joints for many poses: (k, 4) degrees -> (k, 4, 3) hand frame mm (base, 2nd, 3rd, tip).

    The same fast path as :func:`glovedrv.kinematics.forward` restricted to one row (tests check they
    agree), so trying many candidate poses of one finger does not pay for the whole hand.
    """
    t = np.radians(np.atleast_2d(np.asarray(angles_deg, dtype=float)))
    rb = geom.base_rot[row]
    ang = np.empty((t.shape[0], 3))
    if row == 0:
        ang[:, 0] = 0.0
        ang[:, 1] = t[:, 2]
        ang[:, 2] = t[:, 2] + t[:, 3]
        r, p = t[:, 1:2], t[:, 0:1]
        cr, sr, sp = np.cos(r), np.sin(r), np.sin(p)
        du = cr * sp * rb[:, 0] + np.cos(p) * rb[:, 1] + sr * sp * rb[:, 2]
        dv = cr * rb[:, 2] - sr * rb[:, 0]
    else:
        ang[:, 0] = t[:, MP_FLEX]
        ang[:, 1] = ang[:, 0] + t[:, 2]
        ang[:, 2] = ang[:, 1] + t[:, 3]
        ab = t[:, MP_ABD, None]
        du = np.sin(ab) * rb[:, 0] + np.cos(ab) * rb[:, 1]
        dv = np.broadcast_to(rb[:, 2], du.shape)
    lf = geom.lengths[row]
    u = np.cumsum(lf * np.cos(ang), axis=1)
    v = np.cumsum(lf * np.sin(ang), axis=1)
    pts = np.empty((t.shape[0], 4, 3))
    pts[:, 0] = geom.base_pos[row]
    pts[:, 1:] = geom.base_pos[row] + u[..., None] * du[:, None, :] + v[..., None] * dv[:, None, :]
    if geom.mirror:
        pts[..., 0] *= -1.0
    return pts


class HandFk:
    """:func:`glovedrv.kinematics.forward` of one (5, 4) hand with fewer numpy calls (the shadow test runs it
    per frame): the same arithmetic in the same order, so the same points (tests compare them)."""

    def __init__(self, geom: HandGeometry) -> None:
        self.geom = geom
        m = np.zeros((5, 4, 3))  # plane angles = t @ m per row
        m[1:, MP_FLEX, :] = 1.0
        m[1:, 2, 1:] = 1.0  # + pip
        m[1:, 3, 2] = 1.0  # + dip
        m[0, 2, 1:] = 1.0  # thumb: 0, mp, mp + ip
        m[0, 3, 2] = 1.0
        self._m = m
        self._lf = geom.lengths
        rb = geom.base_rot
        self._r0, self._r1, self._r2 = rb[:, :, 0], rb[:, :, 1], rb[:, :, 2]  # (5, 3) base axes in the hand frame
        self._base = geom.base_pos

    def hand(self, angles_deg: Arr) -> Arr:
        """(5, 4) degrees -> (5, 4, 3) hand frame mm, as ``forward(angles_deg, geom)``."""
        t = np.radians(angles_deg)
        ang = np.einsum("rj,rjk->rk", t, self._m)
        lf = self._lf
        u = np.cumsum(lf * np.cos(ang), axis=1)
        v = np.cumsum(lf * np.sin(ang), axis=1)
        s2, c2 = np.sin(t[:, :2]).tolist(), np.cos(t[:, :2]).tolist()
        sp, cp, sr, cr = s2[0][0], c2[0][0], s2[0][1], c2[0][1]
        cu = np.array([[cr * sp, cp, sr * sp]] + [[s2[r][1], c2[r][1], 0.0] for r in range(1, 5)])
        cv = np.array([[-sr, cr]] + [[0.0, 1.0]] * 4)
        du = cu[:, 0:1] * self._r0 + cu[:, 1:2] * self._r1 + cu[:, 2:3] * self._r2  # (5, 3)
        dv = cv[:, 0:1] * self._r0 + cv[:, 1:2] * self._r2
        pts = np.empty((5, 4, 3))
        pts[:, 0] = self._base
        pts[:, 1:] = (u[..., None] * du[:, None, :] + v[..., None] * dv[:, None, :]) + self._base[:, None, :]
        if self.geom.mirror:
            pts[..., 0] *= -1.0
        return pts
