"""IK to a hand-frame point: any finger's joints that put its tip at a 3-D point (shadow space's pattern 4).

The solvers are the ones the visible-tip IK uses: :func:`glovedrv.ik.fingers.solve_analytic` for the long
fingers and :func:`glovedrv.ik.thumb.solve_thumb_analytic` for the thumb, both in closed form on the
synergy-coupled chain (DIP = k PIP, IP = k MP). This module only moves the points into the finger's base
frame. Results are clamped; the caller checks how close the tip got.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from glovedrv.ik.fingers import FingerModel, hand_to_base, solve_analytic
from glovedrv.ik.thumb import solve_thumb_analytic, thumb_reach_curve
from glovedrv.kinematics import HandGeometry
from glovedrv.limits import JointLimits
from glovedrv.profile.models import HandProfile

Arr = npt.NDArray[np.float64]


class PointIk:
    """``ik(row, target_hand_mm (3,)) -> (4,) degrees`` (clamped), for one profile."""

    def __init__(self, prof: HandProfile, geom: HandGeometry | None = None) -> None:
        self.geom = geom or HandGeometry.from_profile(prof)
        self.limits = JointLimits.from_profile(prof)
        self.fingers = FingerModel.from_profile(prof, self.geom)
        self._thumb_reach = thumb_reach_curve(self.limits, self.geom.lengths[0])

    def __call__(self, row: int, target_hand_mm: Arr) -> Arr | None:
        sol = self.solve_many(row, np.asarray(target_hand_mm, dtype=float)[None])[0]
        return sol if np.all(np.isfinite(sol)) else None

    def solve_many(self, row: int, targets_hand_mm: Arr) -> Arr:
        """(k, 3) hand-frame targets -> (k, 4) clamped joints of finger ``row`` (NaN rows for non-finite targets)."""
        rows = np.full(len(targets_hand_mm), row, dtype=np.intp)
        qb = hand_to_base(np.asarray(targets_hand_mm, dtype=float), self.geom, rows)
        ok = np.all(np.isfinite(qb), axis=1)
        out = np.full((qb.shape[0], 4), np.nan)
        if np.any(ok):
            if row == 0:
                out[ok] = solve_thumb_analytic(self.limits, self.geom.lengths[0], qb[ok], self._thumb_reach)[0]
            else:
                out[ok] = solve_analytic(self.fingers, rows[ok] - 1, qb[ok])[0]
        return out
