"""Beyond the thesis: the hidden thumb's joints from its aspect-table reading under a real-hand grasp prior.

The thesis reads the hidden thumb's total angle T = CM palmar + MP + IP from the aspect tables (§9,
:class:`glovedrv.estimation.strategies.AspectTableStrategy`) and splits it along the synergies (eq. 4.7,
4.6, 2.3). Two things make that split wrong on real hands:

- once the thumb lies behind the palm, narrowing the silhouette no further, the aspect stops telling T
  apart (a thumb opposed around a ball reads as far curled as one folded into a fist); the reading is
  weak evidence there, not a measurement;
- real thumbs do not follow IP = 4/3 MP or the MP(CM) cubic: a thumb opposed around an object keeps
  its MP and IP part-way while CM palmar is large; a thumb folded onto curled fingers bends them more.

``aspect_prior`` (policy ``best``, in place of ``aspect_table``) keeps the aspect reading as evidence and
gives the joints as the posterior mean under a prior of two Gaussian components over (CM palmar, MP, IP):

- **relaxed**: a thumb beside the open hand (CM 20, MP 10, IP 10; sd 10, 8, 8);
- **opposed**: a thumb behind the palm, CM palmar 55 (sd 12); its MP and IP (sd 10 and 12) between
  "around an object" (MP 25, IP 20) and "folded onto curled fingers" (MP 40, IP 40), by the long fingers'
  previous estimate: around an object all four are part-way; in a fist the thumb folds onto the curled
  fingers, in a gesture (some fingers out, the others folded) it holds the folded ones down. So the means
  move from the first to the second as the two most curled fingers' mean PIP goes from 60 to 90 degrees,
  or as their mean exceeds that of the two least curled by 20 to 50 degrees, whichever is further.

The reading is T_a with a standard deviation of 30 degrees. Each component's posterior given T_a is the
Gaussian update along the sum (``mu + var * (T_a - sum(mu)) / (sum(var) + sd_a^2)``); the components are
weighted by their prior weight (1/2 each) times how well each explains T_a. CM radial follows eq. 4.8 of
the answer's T (:meth:`glovedrv.ik.thumb.ThumbSynergy.radial`), as in the thesis. The constants are set
from how real hands grasp, not fitted: none was chosen on the frames any figure reports.

The answer's ``source`` stays ``aspect_table`` (the aspect tables are its evidence); ``extra`` holds the
reading (``thumb_total_deg``), ``opposed_weight`` (0..1) and ``fold`` (0 around an object .. 1 folded).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from glovedrv.estimation.strategies import AspectTableStrategy
from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.ik.thumb import ThumbSynergy
from glovedrv.joints import CM_PALMAR, CM_RADIAL, PIP, T_IP, T_MP
from glovedrv.profile.models import HandProfile
from glovedrv.settings import Settings

log = logging.getLogger(__name__)

NAME = "aspect_prior"

Triple = tuple[float, float, float]  # (CM palmar, MP, IP), degrees


@dataclass(frozen=True)
class ThumbPriorSettings:
    """The prior's constants (degrees; docs/temporal.md, "Hidden thumb: a grasp prior")."""

    reading_sd_deg: float = 30.0  # the aspect table's T as evidence
    relaxed_mean_deg: Triple = (20.0, 10.0, 10.0)
    relaxed_sd_deg: Triple = (10.0, 8.0, 8.0)
    opposed_object_deg: Triple = (55.0, 25.0, 20.0)  # behind the palm, around an object
    opposed_folded_deg: Triple = (55.0, 40.0, 40.0)  # behind the palm, folded onto curled fingers
    opposed_sd_deg: Triple = (12.0, 10.0, 12.0)
    relaxed_weight: float = 0.5  # prior weight of the relaxed component (the opposed one has the rest)
    object_pip_deg: float = 60.0  # mean PIP of the two most curled long fingers: around an object ...
    folded_pip_deg: float = 90.0  # ... folded
    gesture_spread_deg: float = 20.0  # the two most curled long fingers this much more bent than the others: a gesture


def fold_of(angles_deg: Any, s: ThumbPriorSettings) -> float:
    """0 (the long fingers around an object) .. 1 (folded) from a (5, 4) estimate: the larger of how far the
    two most curled long fingers are bent (their mean PIP from ``object_pip_deg`` to ``folded_pip_deg``) and
    how far apart they are from the two least curled (the difference of the two means from
    ``gesture_spread_deg`` to that + ``folded_pip_deg`` - ``object_pip_deg``: a gesture's folded fingers)."""
    rows = angles_deg.tolist() if isinstance(angles_deg, np.ndarray) else angles_deg
    pips = sorted((float(rows[r][PIP]) for r in range(1, 5)), reverse=True)
    top, low = 0.5 * (pips[0] + pips[1]), 0.5 * (pips[2] + pips[3])
    span = s.folded_pip_deg - s.object_pip_deg
    tight = (top - s.object_pip_deg) / span
    gesture = (top - low - s.gesture_spread_deg) / span
    return min(max(tight, gesture, 0.0), 1.0)


def posterior(total_deg: float, fold: float, s: ThumbPriorSettings) -> tuple[Triple, float]:
    """(CM palmar, MP, IP) degrees, the posterior mean given the reading ``total_deg``, and the opposed
    component's posterior weight. Plain floats: three joints, two components."""
    opp = tuple(o + fold * (f - o) for o, f in zip(s.opposed_object_deg, s.opposed_folded_deg, strict=True))
    comps = ((s.relaxed_weight, s.relaxed_mean_deg, s.relaxed_sd_deg),
             (1.0 - s.relaxed_weight, opp, s.opposed_sd_deg))
    means, logw = [], []
    for w, mu, sd in comps:
        var = [x * x for x in sd]
        v = var[0] + var[1] + var[2] + s.reading_sd_deg ** 2  # variance of the reading under this component
        r = total_deg - (mu[0] + mu[1] + mu[2])
        k = r / v
        means.append([m + vj * k for m, vj in zip(mu, var, strict=True)])
        logw.append(math.log(max(w, 1e-12)) - 0.5 * (r * r / v + math.log(v)))
    p_opp = 1.0 / (1.0 + math.exp(min(logw[0] - logw[1], 700.0)))
    m0, m1 = means
    return (m0[0] + p_opp * (m1[0] - m0[0]), m0[1] + p_opp * (m1[1] - m0[1]), m0[2] + p_opp * (m1[2] - m0[2])), p_opp


class AspectPriorStrategy:
    """Hidden thumb: the aspect tables' T as evidence under the grasp prior (module docstring)."""

    name = NAME

    def __init__(self, hand: HandProfile, settings: Settings | Mapping[str, Any] | None = None,
                 prior: ThumbPriorSettings | None = None) -> None:
        self.aspect = AspectTableStrategy(hand, settings)
        self.syn = ThumbSynergy.from_profile(hand)
        self.prior = prior or ThumbPriorSettings()
        self._lo, self._hi = self.syn.lo.tolist(), self.syn.hi.tolist()

    def reset(self) -> None:
        pass

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        got = self.aspect.estimate(ctx, fingers)
        a = got.get(0)
        if a is None:
            return {}
        total = float(a.extra["thumb_total_deg"])
        fold = fold_of(ctx.history[-1].angles_deg, self.prior) if ctx.history else 0.5
        m, p_opp = posterior(total, fold, self.prior)
        lo, hi = self._lo, self._hi
        cm = min(max(m[0], lo[CM_PALMAR]), hi[CM_PALMAR])
        mp = min(max(m[1], lo[T_MP]), hi[T_MP])
        ip = min(max(m[2], lo[T_IP]), hi[T_IP])
        t = cm + mp + ip
        ra, rb, rc, rd = self.syn.radial_cubic  # eq. 4.8, as ThumbSynergy.radial on one value
        radial = min(max(((ra * t + rb) * t + rc) * t + rd, lo[CM_RADIAL]), hi[CM_RADIAL])
        ang = np.array([cm, radial, mp, ip])
        return {0: FingerAnswer(ang, "aspect_table", a.confidence,
                                {"thumb_total_deg": total, "opposed_weight": p_opp, "fold": fold})}


@hookimpl
def glovedrv_register_occlusion_strategies(register: Register) -> None:
    """Built-in plugin: ``aspect_prior``, ``AspectPriorStrategy(ctx.hand, ctx.settings)``."""
    register(NAME, lambda ctx: AspectPriorStrategy(ctx.hand, ctx.settings))
