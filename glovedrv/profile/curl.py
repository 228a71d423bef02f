"""The per-finger 0..1 curl range of the OSC and OpenGloves mappings (docs/profiles.md, ``curl_range``).

A finger's curl is its flexion sum (long fingers MP + PIP + DIP, thumb CM palmar + MP + IP) mapped
linearly from ``open_deg`` (curl 0) to ``fist_deg`` (curl 1). ``glovedrv setup`` measures both from the
user's open hand and fist; a finger without a range uses the sums of its joint limits, as before.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from glovedrv.joints import FINGERS
from glovedrv.profile.models import HandProfile

F64 = npt.NDArray[np.float64]


def curl_bounds_deg(hand: HandProfile | None, lo_sum_deg: F64, hi_sum_deg: F64) -> tuple[F64, F64]:
    """(open, fist), each (5,) degrees: the profile's ``curl_range`` where set, else ``lo_sum_deg`` /
    ``hi_sum_deg`` (the joint limits' flexion sums the caller computed)."""
    lo = np.array(lo_sum_deg, dtype=float, copy=True)
    hi = np.array(hi_sum_deg, dtype=float, copy=True)
    if hand is None:
        return lo, hi
    for i, f in enumerate(FINGERS):
        r = getattr(hand.curl_range, f)
        if r is not None:
            lo[i], hi[i] = r.open_deg, r.fist_deg
    return lo, hi
