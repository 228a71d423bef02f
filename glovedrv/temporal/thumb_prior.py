"""Beyond the thesis: the hidden thumb's joints from its aspect-table reading under a real-hand grasp prior.

The thesis reads the hidden thumb's total angle T = CM palmar + MP + IP from the aspect tables (§9,
:class:`glovedrv.estimation.strategies.AspectTableStrategy`) and splits it along the synergies (eq. 4.7,
4.6, 2.3). Two things make that split wrong on real hands:

- once the thumb lies behind the palm, narrowing the silhouette no further, the aspect stops telling T
  apart (a thumb opposed around a ball reads as far curled as one tucked into the palm); the reading is
  weak evidence there, not a measurement;
- real thumbs do not follow IP = 4/3 MP or the MP(CM) cubic: a thumb opposed around an object keeps
  its MP and IP part-way while CM palmar is large; a thumb folded onto curled fingers bends them more.

``aspect_prior`` (policy ``best``, in place of ``aspect_table``) keeps the aspect reading as evidence and
gives the joints as the posterior mean under a prior of two Gaussian components over (CM palmar, MP, IP):

- **relaxed**: a thumb beside the open hand (CM 20, MP 10, IP 10; sd 10, 8, 8);
- **behind the palm** (sd 12, 10, 12), its mean set by what the long fingers do in the previous estimate
  (:func:`hand_state`): **around an object** (CM 55, MP 25, IP 20) when all four are part-way;
  **folded onto the fingers** (CM 55, MP 40, IP 40) in a fist, where the thumb wraps the curled fingers,
  and in a gesture (some fingers out, the others folded), where it holds the folded ones down;
  **tucked into the palm** (CM 80, MP 50, IP 60) when the long fingers are straight -- a thumb whose tip
  the camera cannot see behind an open hand lies across the palm. "Folded" counts as far as the two most
  curled fingers' mean PIP goes from 60 to 90 degrees, or their mean exceeds that of the two least
  curled by 20 to 50 degrees, whichever is further; "tucked" as far as the two most curled fingers' mean
  PIP falls from 30 to 10 degrees; the rest is "around an object".

The reading is T_a with a standard deviation of 30 degrees. Each component's posterior given T_a is the
Gaussian update along the sum (``mu + var * (T_a - sum(mu)) / (sum(var) + sd_a^2)``); the components are
weighted by their prior weight (1/2 each) times how well each explains T_a. CM radial follows eq. 4.8 of
the answer's T (:meth:`glovedrv.limits.JointLimits.thumb_radial1`), as in the thesis. The constants are set
from how real hands hold their thumbs, not fitted: none was chosen on the frames any figure reports.

The reading is the registered ``aspect_table`` strategy's (found in ``ctx.strategies``). The answer's
``source`` stays ``aspect_table`` (the aspect tables are its evidence) and its ``thumb_total_deg`` is the
reading; ``extra`` holds ``opposed_weight`` (0..1: the behind-the-palm component's posterior weight),
``fold`` and ``tucked`` (0..1 each, :func:`hand_state`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer, OcclusionStrategy
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.joints import CM_PALMAR, PIP, T_IP, T_MP
from glovedrv.limits import JointLimits
from glovedrv.profile.models import HandProfile
from glovedrv.settings import Settings

log = logging.getLogger(__name__)

NAME = "aspect_prior"

Triple = tuple[float, float, float]  # (CM palmar, MP, IP), degrees


@dataclass(frozen=True)
class ThumbPriorSettings:
    """The prior's constants (degrees; docs/temporal.md, "the hidden thumb's grasp prior")."""

    reading_sd_deg: float = 30.0  # the aspect table's T as evidence
    relaxed_mean_deg: Triple = (20.0, 10.0, 10.0)
    relaxed_sd_deg: Triple = (10.0, 8.0, 8.0)
    object_deg: Triple = (55.0, 25.0, 20.0)  # behind the palm, around an object
    folded_deg: Triple = (55.0, 40.0, 40.0)  # behind the palm, folded onto curled fingers
    tucked_deg: Triple = (80.0, 50.0, 60.0)  # tucked into the palm of an open hand
    palm_sd_deg: Triple = (12.0, 10.0, 12.0)  # the behind-the-palm component's spread
    relaxed_weight: float = 0.5  # prior weight of the relaxed component (the behind-the-palm one has the rest)
    object_pip_deg: float = 60.0  # mean PIP of the two most curled long fingers: around an object ...
    folded_pip_deg: float = 90.0  # ... folded
    gesture_spread_deg: float = 20.0  # the two most curled this much more bent than the two least: a gesture
    open_pip_deg: float = 10.0  # the two most curled long fingers' mean PIP: straight (the thumb tucked) ...
    part_pip_deg: float = 30.0  # ... no longer straight


def hand_state(angles_deg: Any, s: ThumbPriorSettings) -> tuple[float, float]:
    """(fold, tucked), each 0..1, from a (5, 4) estimate of the long fingers (module docstring)."""
    rows = angles_deg.tolist() if isinstance(angles_deg, np.ndarray) else angles_deg
    pips = sorted((float(rows[r][PIP]) for r in range(1, 5)), reverse=True)
    top, low = 0.5 * (pips[0] + pips[1]), 0.5 * (pips[2] + pips[3])
    span = s.folded_pip_deg - s.object_pip_deg
    tucked = min(max((s.part_pip_deg - top) / (s.part_pip_deg - s.open_pip_deg), 0.0), 1.0)
    fold = min(max((top - s.object_pip_deg) / span, (top - low - s.gesture_spread_deg) / span, 0.0), 1.0)
    return fold * (1.0 - tucked), tucked


def posterior(total_deg: float, fold: float, tucked: float, s: ThumbPriorSettings) -> tuple[Triple, float]:
    """(CM palmar, MP, IP) degrees, the posterior mean given the reading ``total_deg``, and the
    behind-the-palm component's posterior weight. Plain floats: three joints, two components."""
    palm = tuple(o + fold * (f - o) + tucked * (t - o)
                 for o, f, t in zip(s.object_deg, s.folded_deg, s.tucked_deg, strict=True))
    comps = ((s.relaxed_weight, s.relaxed_mean_deg, s.relaxed_sd_deg),
             (1.0 - s.relaxed_weight, palm, s.palm_sd_deg))
    means, logw = [], []
    for w, mu, sd in comps:
        var = [x * x for x in sd]
        v = var[0] + var[1] + var[2] + s.reading_sd_deg ** 2  # variance of the reading under this component
        r = total_deg - (mu[0] + mu[1] + mu[2])
        k = r / v
        means.append([m + vj * k for m, vj in zip(mu, var, strict=True)])
        logw.append(math.log(max(w, 1e-12)) - 0.5 * (r * r / v + math.log(v)))
    p_palm = 1.0 / (1.0 + math.exp(min(logw[0] - logw[1], 700.0)))
    m0, m1 = means
    return (m0[0] + p_palm * (m1[0] - m0[0]), m0[1] + p_palm * (m1[1] - m0[1]),
            m0[2] + p_palm * (m1[2] - m0[2])), p_palm


class AspectPriorStrategy:
    """Hidden thumb: the aspect tables' T as evidence under the grasp prior (module docstring)."""

    name = NAME

    def __init__(self, hand: HandProfile, settings: Settings | Mapping[str, Any] | None = None,
                 prior: ThumbPriorSettings | None = None, aspect: OcclusionStrategy | str = "aspect_table") -> None:
        # the aspect reading: a strategy object, or the name of the pipeline's registered one (ctx.strategies)
        self.aspect = aspect
        self.limits = JointLimits.from_profile(hand)
        self.prior = prior or ThumbPriorSettings()

    def reset(self) -> None:
        pass

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        aspect = ctx.strategies.get(self.aspect) if isinstance(self.aspect, str) else self.aspect
        if aspect is None:
            return {}
        a = aspect.estimate(ctx, fingers).get(0)
        if a is None or a.thumb_total_deg is None:
            return {}
        total = float(a.thumb_total_deg)
        if not math.isfinite(total):
            return {}
        fold, tucked = hand_state(ctx.history[-1].angles_deg, self.prior) if ctx.history else (0.5, 0.0)
        m, p_palm = posterior(total, fold, tucked, self.prior)
        lim = self.limits
        cm, mp, ip = lim.clip_joint1(0, CM_PALMAR, m[0]), lim.clip_joint1(0, T_MP, m[1]), lim.clip_joint1(0, T_IP, m[2])
        ang = np.array([cm, self.limits.thumb_radial1(cm + mp + ip), mp, ip])  # eq. 4.8
        return {0: FingerAnswer(ang, "aspect_table", a.confidence,
                                {"opposed_weight": p_palm, "fold": fold, "tucked": tucked}, thumb_total_deg=total)}


@hookimpl
def glovedrv_register_occlusion_strategies(register: Register) -> None:
    """Built-in plugin: ``aspect_prior``, ``AspectPriorStrategy(ctx.hand, ctx.settings)``."""
    register(NAME, lambda ctx: AspectPriorStrategy(ctx.hand, ctx.settings))
