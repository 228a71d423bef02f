"""Table generation's prior: a documented share of poses dwells at the ends of the fingers' ranges."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from glovedrv.estimation.tablegen import GenerationSettings, sample_poses
from glovedrv.joints import DIP, MP_FLEX, PIP
from glovedrv.limits import clamp
from glovedrv.profile.io import load_hand_profile

PROF = load_hand_profile("default_right")


def shares(s: GenerationSettings, n: int = 6000) -> tuple[float, float, np.ndarray]:
    a, _ = sample_poses(PROF, n, np.random.default_rng(5), s)
    f = a[:, 1:]
    fist = np.all((f[..., PIP] >= 88) & (f[..., MP_FLEX] >= 78), axis=1)
    flat = np.all((f[..., PIP] <= 12) & (f[..., MP_FLEX] <= 12), axis=1)
    return float(fist.mean()), float(flat.mean()), a


def test_limit_dwelling_shares_are_what_the_settings_say():
    s = GenerationSettings(limit_fist_frac=0.10, limit_flat_frac=0.05)  # off by default
    fist, flat, a = shares(s)
    assert abs(fist - s.limit_fist_frac) < 0.04 and fist >= 0.8 * s.limit_fist_frac
    assert abs(flat - s.limit_flat_frac) < 0.03 and flat >= 0.8 * s.limit_flat_frac
    assert np.allclose(clamp(a, PROF), a)  # still within the limits
    # a clenched fist presses the DIP past the 2/3 synergy on average
    clenched = np.all(a[:, 1:, PIP] >= 88, axis=1)
    assert np.mean(a[clenched][:, :, DIP] / a[clenched][:, :, PIP]) > PROF.synergies.dip_per_pip
    assert GenerationSettings().limit_fist_frac == 0.0 == GenerationSettings().limit_flat_frac
    off_fist, off_flat, _ = shares(replace(s, limit_fist_frac=0.0, limit_flat_frac=0.0))
    assert off_fist < fist / 2 and off_flat < flat / 2  # without it, far fewer poses sit at the ends
