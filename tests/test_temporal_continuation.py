"""§5 continuation: history rules, correlation cubics vs the raw fallback, time cubics, thumb analogue."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.profile.models import ContinuationSettings
from glovedrv.temporal.continuation import FingerHistory, correlation_test, fit_finger

CFG = ContinuationSettings()
MP_FROM_PIP = [-0.00012, 0.018, 0.3]  # the S-shaped placeholder synergy


def synergy_mp(pip):
    a, b, c = MP_FROM_PIP
    return ((a * pip + b) * pip + c) * pip


def closing(t):
    """A finger closing on the grasp synergy: PIP accelerates, MP follows the S cubic, abduction drifts."""
    pip = 10.0 + 120.0 * t + 60.0 * t**2
    a = np.stack([synergy_mp(pip), 5.0 - 20.0 * t + 30.0 * t**3, pip, 2 / 3 * pip], axis=-1)
    return a


def test_equal_frames_are_not_added():
    h = FingerHistory(maxlen=8, equal_tol_deg=0.05)
    a = np.array([10.0, 0.0, 20.0, 13.0])
    assert h.push(0.0, a)
    assert not h.push(0.033, a + 0.01)  # a pause: same angles
    assert not h.push(0.0, a + 5)  # not newer
    assert h.push(0.066, a + 1.0)
    assert len(h) == 2
    for k in range(20):
        h.push(0.1 + k * 0.03, a + 2 + k)
    assert len(h) == 8  # keeps the last n
    t, arr = h.arrays()
    assert np.all(np.diff(t) > 0) and arr.shape == (8, 4)


def test_correlated_motion_uses_correlation_cubics_and_continues_it():
    t = np.arange(8) / 30.0
    fit = fit_finger(t, closing(t), CFG, 2 / 3)
    assert fit is not None and fit.method == "correlation"
    t_next = 8 / 30.0
    pred = fit.evaluate(t_next)
    truth = closing(np.array(t_next))
    assert np.max(np.abs(pred - truth)) < 1.0
    assert pred[3] == pytest.approx(2 / 3 * pred[2])


def test_correlation_path_matches_the_equations_step_by_step():
    """Independent reference: eq. 2.6/2.7 with np.polyfit on raw values, recompute, eq. 2.8/2.9, eq. 2.10."""
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 0.3, 8))
    a = closing(t / 0.3 * 0.25) + rng.normal(0, 0.5, (8, 4))
    fit = fit_finger(t, a, CFG, 2 / 3)
    assert fit.method == "correlation"
    mp, abd, pip = a[:, 0], a[:, 1], a[:, 2]
    pip2 = np.polyval(np.polyfit(mp, pip, 3), mp)  # eq. 2.6
    mp2 = np.polyval(np.polyfit(pip, mp, 3), pip)  # eq. 2.7
    tn = 0.33
    ref = [np.polyval(np.polyfit(t, mp2, 3), tn), np.polyval(np.polyfit(t, abd, 3), tn),
           np.polyval(np.polyfit(t, pip2, 3), tn)]
    assert np.allclose(fit.evaluate(tn)[:3], ref, atol=1e-6)


def test_fixed_joint_falls_back_to_raw_time_cubics():
    t = np.arange(8) / 30.0
    a = np.zeros((8, 4))
    a[:, 0] = 40.0  # MP fixed (Fig. 2.9)
    a[:, 2] = 20 + 100 * t - 50 * t**3
    fit = fit_finger(t, a, CFG, 2 / 3)
    assert fit.method == "raw" and fit.reason == "fixed"
    tn = 9 / 30.0
    assert fit.evaluate(tn)[2] == pytest.approx(20 + 100 * tn - 50 * tn**3, abs=1e-6)  # eq. 2.12 exact on a cubic
    assert fit.evaluate(tn)[0] == pytest.approx(40.0, abs=1e-6)


def test_uncorrelated_scatter_falls_back_to_raw():
    rng = np.random.default_rng(0)
    t = np.arange(8) / 30.0
    a = np.zeros((8, 4))
    a[:, 0] = rng.uniform(10, 80, 8)
    a[:, 2] = rng.uniform(10, 80, 8)
    x, y = a[:, 0], a[:, 2]
    r = abs(np.corrcoef(x, y)[0, 1])
    assert (correlation_test(x, y, CFG) == "uncorrelated") == (r < CFG.min_abs_correlation)
    a[:, 2] = np.array([50, 20, 70, 30, 60, 25, 65, 35.0])  # zig-zag against a rising MP: r ~ 0
    a[:, 0] = np.linspace(10, 80, 8)
    fit = fit_finger(t, a, CFG, 2 / 3)
    assert abs(np.corrcoef(a[:, 0], a[:, 2])[0, 1]) < CFG.min_abs_correlation
    assert (fit.method, fit.reason) == ("raw", "uncorrelated")
    a[:, 2] = 0.5 * a[:, 0] + 10  # now perfectly correlated
    assert correlation_test(a[:, 0], a[:, 2], CFG) == ""
    a[:, 2] = a[::-1, 2]  # anti-correlated is still correlated
    assert correlation_test(a[:, 0], a[:, 2], CFG) == ""


def test_abduction_is_a_time_cubic_and_thumb_uses_its_own_ratio():
    t = np.linspace(0, 0.25, 7)
    a = closing(t)
    a[:, 1] = 3 - 40 * t + 100 * t**2 + 200 * t**3
    fit = fit_finger(t, a, CFG, 4 / 3)
    tn = 0.28
    assert fit.evaluate(tn)[1] == pytest.approx(3 - 40 * tn + 100 * tn**2 + 200 * tn**3, abs=1e-6)
    v = fit.evaluate(tn)
    assert v[3] == pytest.approx(4 / 3 * v[2])


def test_extrapolation_horizon_and_short_history():
    t = np.arange(8) / 30.0
    fit = fit_finger(t, closing(t), CFG, 2 / 3)
    far = fit.evaluate(100.0)
    assert np.allclose(far, fit.evaluate(t[-1] + CFG.max_extrapolation_s))
    assert fit_finger(t[:3], closing(t[:3]), CFG, 2 / 3) is None  # fewer than min_frames
    many = fit.evaluate(np.array([0.1, 0.2, 0.3]))
    assert many.shape == (3, 4)


def test_batched_fit_equals_single_fits():
    from glovedrv.temporal.continuation import fit_fingers

    rng = np.random.default_rng(5)
    hists = []
    for k in range(6):
        n = [8, 5, 4, 8, 3, 6][k]
        t = np.sort(rng.uniform(0, 0.3, n))
        a = closing(t) + rng.normal(0, [0.3, 0.3, 0.3, 0.3][k % 4] * (k + 1), (n, 4))
        if k == 3:
            a[:, 0] = 30.0  # fixed
        hists.append((t, a))
    batch = fit_fingers(hists, CFG, [2 / 3] * 6)
    for (t, a), b in zip(hists, batch, strict=True):
        single = fit_finger(t, a, CFG, 2 / 3)
        if single is None:
            assert b is None
            continue
        assert (b.method, b.reason) == (single.method, single.reason)
        tq = np.array([t[-1], t[-1] + 0.05])
        assert np.allclose(b.evaluate(tq), single.evaluate(tq), atol=1e-6)
