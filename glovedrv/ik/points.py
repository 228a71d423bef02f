"""A small local IK for shadow-space pattern 4: one finger's joints that put its tip at a hand-frame point.

Used by :class:`glovedrv.temporal.shadow.ShadowModel` when no estimator IK is supplied. Long fingers
are solved in closed form on the synergy-constrained chain (DIP = k PIP): the MP abduction is the
target's azimuth in the base frame, the PIP is read from the monotone reach-vs-PIP curve, and the MP
flexion is the remaining plane angle. The thumb (IP = k MP) likewise: MP from the reach, CM palmar
and CM radial from the direction (closed form). Results are clamped; the caller checks how close the tip got.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from glovedrv.joints import CM_PALMAR, CM_RADIAL, DIP, MP_ABD, MP_FLEX, PIP, T_IP, T_MP
from glovedrv.kinematics import HandGeometry, dh_finger_tips_base
from glovedrv.limits import JointLimits
from glovedrv.profile.models import HandProfile

Arr = npt.NDArray[np.float64]


class LocalIk:
    """``ik(row, target_hand_mm (3,)) -> (4,) degrees`` (clamped), for one profile."""

    def __init__(self, prof: HandProfile, geom: HandGeometry | None = None) -> None:
        self.geom = geom or HandGeometry.from_profile(prof)
        self.limits = JointLimits.from_profile(prof)
        self.dip_k = prof.synergies.dip_per_pip
        self.ip_k = prof.synergies.ip_per_mp
        self._pip_grid = np.linspace(0.0, 100.0, 401)
        pr = np.radians(self._pip_grid)
        self._reach = []
        self._phase = []
        for row in range(5):
            l3, l2, l1 = self.geom.lengths[row]
            w = l3 + l2 * np.exp(1j * pr) + l1 * np.exp(1j * pr * (1.0 + self.dip_k))
            self._reach.append(np.abs(w))
            self._phase.append(np.degrees(np.angle(w)))

        lo, hi = self.limits.lo[0, T_MP], self.limits.hi[0, T_MP]
        self._t_mp = np.linspace(lo, hi, 301)
        m = np.radians(self._t_mp)
        l03, l02, l01 = self.geom.lengths[0]
        self._t_u = l03 + l02 * np.cos(m) + l01 * np.cos(m * (1.0 + self.ip_k))
        self._t_v = l02 * np.sin(m) + l01 * np.sin(m * (1.0 + self.ip_k))
        self._t_reach = np.hypot(self._t_u, self._t_v)

    def to_base(self, row: int, target_hand_mm: Arr) -> Arr:
        """Hand-frame point(s) (..., 3) -> finger ``row``'s base frame."""
        q = np.array(target_hand_mm, dtype=float)
        if self.geom.mirror:
            q[..., 0] = -q[..., 0]
        return (q - self.geom.base_pos[row]) @ self.geom.base_rot[row]

    def __call__(self, row: int, target_hand_mm: Arr) -> Arr | None:
        sol = self.solve_many(row, np.asarray(target_hand_mm, dtype=float)[None])[0]
        return sol if np.all(np.isfinite(sol)) else None

    def solve_many(self, row: int, targets_hand_mm: Arr) -> Arr:
        """(k, 3) hand-frame targets -> (k, 4) clamped joints (NaN rows for non-finite targets)."""
        qb = self.to_base(row, targets_hand_mm)
        ok = np.all(np.isfinite(qb), axis=1)
        out = np.full((qb.shape[0], 4), np.nan)
        if np.any(ok):
            out[ok] = self._thumb(qb[ok]) if row == 0 else self._finger(row, qb[ok])
        return out

    def _finger(self, row: int, qb: Arr) -> Arr:
        k = qb.shape[0]
        x, y, z = qb[:, 0], qb[:, 1], qb[:, 2]
        rho = np.linalg.norm(qb, axis=1)
        i = np.argmin(np.abs(self._reach[row][None] - rho[:, None]), axis=1)
        pip = self._pip_grid[i]
        cands = np.empty((2, k, 4))
        for m, sign in enumerate((1.0, -1.0)):  # tip in front of / curled behind the MP joint's vertical
            u = sign * np.hypot(x, y)
            cands[m, :, MP_ABD] = np.degrees(np.arctan2(sign * x, sign * y))
            cands[m, :, MP_FLEX] = np.degrees(np.arctan2(z, u)) - self._phase[row][i]
            cands[m, :, PIP], cands[m, :, DIP] = pip, self.dip_k * pip
        cands = self.limits.clamp_finger(row, cands)
        tips = dh_finger_tips_base(cands, self.geom.lengths[row])[..., 3, :]  # (2, k, 3)
        pick = np.argmin(np.sum((tips - qb[None]) ** 2, axis=-1), axis=0)
        return cands[pick, np.arange(k)]

    def _thumb(self, qb: Arr) -> Arr:
        """Closed form: |tip - CM| fixes MP (IP = k MP); then with u, v the tip's coordinates along the
        metacarpal and toward its flexion side, y = u cos(palmar) and (x, z) is (u sin(palmar), v)
        turned by the radial angle (kinematics.forward's thumb fast path)."""
        rho = np.linalg.norm(qb, axis=1)
        i = np.argmin(np.abs(self._t_reach[None] - rho[:, None]), axis=1)
        mp, u, v = self._t_mp[i], self._t_u[i], self._t_v[i]
        p = np.arccos(np.clip(qb[:, 1] / np.maximum(u, 1e-9), -1.0, 1.0))
        r = np.arctan2(qb[:, 2], qb[:, 0]) - np.arctan2(v, u * np.sin(p))
        r = (r + np.pi) % (2 * np.pi) - np.pi
        out = np.empty((qb.shape[0], 4))
        out[:, CM_PALMAR], out[:, CM_RADIAL], out[:, T_MP] = np.degrees(p), np.degrees(r), mp
        out[:, T_IP] = self.ip_k * mp
        return self.limits.clamp_finger(0, out)
