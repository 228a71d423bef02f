"""One Euro output filter: passes a constant, cuts jitter on a still hand, adapts to speed."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.temporal.filters import OneEuroFilter

FPS = 30.0


def run(f, xs):
    return np.array([f.filter(i / FPS, x) for i, x in enumerate(xs)])


def test_constant_passes_and_bad_times_hold():
    f = OneEuroFilter(min_cutoff_hz=1.0, beta=0.1, d_cutoff_hz=1.0)
    out = run(f, np.full((20, 5, 4), 33.0))
    assert np.allclose(out, 33.0)
    assert np.allclose(f.filter(0.0, np.zeros((5, 4))), 33.0)  # not newer: previous output
    with pytest.raises(ValueError):
        OneEuroFilter(min_cutoff_hz=0.0)


def test_jitter_is_reduced_on_a_still_hand():
    rng = np.random.default_rng(1)
    xs = 40.0 + rng.normal(0, 1.0, (300, 5, 4))
    out = run(OneEuroFilter(min_cutoff_hz=1.0, beta=0.02), xs)
    assert out[30:].std() < 0.5 * xs[30:].std()


def test_higher_beta_lags_less_on_a_fast_motion():
    t = np.arange(60) / FPS
    ramp = np.minimum(t * 300.0, 90.0)[:, None, None] * np.ones((1, 5, 4))  # 300 deg/s up to 90
    lag_slow = np.abs(run(OneEuroFilter(min_cutoff_hz=1.0, beta=0.0), ramp) - ramp)[:15].mean()
    lag_fast = np.abs(run(OneEuroFilter(min_cutoff_hz=1.0, beta=0.1), ramp) - ramp)[:15].mean()
    assert lag_fast < 0.5 * lag_slow
    f = OneEuroFilter(min_cutoff_hz=1.0, beta=0.1)
    out = run(f, ramp)
    assert out[-1, 0, 0] == pytest.approx(90.0, abs=1.0)  # converges after the motion stops
    f.reset()
    assert np.allclose(f.filter(5.0, np.zeros((5, 4))), 0.0)  # after reset: passes through
