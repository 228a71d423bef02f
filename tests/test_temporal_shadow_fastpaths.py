"""Fast paths of the shadow / continuation strategies' history: plain-float pushes
and reused fits for unchanged histories, with the results of the plain numpy code."""

from __future__ import annotations

import numpy as np

from glovedrv.temporal import continuation as cont
from glovedrv.temporal.continuation import FingerHistory, fit_fingers


def _reference_push(hist: list, t_s: float, a, tol: float) -> bool:
    """FingerHistory.push as it was written with numpy (the semantics the fast path keeps)."""
    a = np.asarray(a, dtype=float).reshape(4)
    if not np.all(np.isfinite(a)) or not np.isfinite(t_s):
        return False
    if hist:
        if t_s <= hist[-1][0]:
            return False
        if np.max(np.abs(a - hist[-1][1])) <= tol:
            return False
    hist.append((float(t_s), a.copy()))
    return True


def test_history_push_keeps_the_numpy_semantics():
    rng = np.random.default_rng(1)
    h, ref = FingerHistory(maxlen=6, equal_tol_deg=0.05), []
    for i in range(300):
        a = np.round(rng.normal(size=4) * 3, 1) * (rng.random() < 0.7)  # many exact repeats (zeros)
        if rng.random() < 0.05:
            a[rng.integers(4)] = np.nan if rng.random() < 0.5 else np.inf
        t = i * 0.03 if rng.random() > 0.05 else (i - 3) * 0.03  # some not newer
        a_in = a.tolist() if i % 5 == 0 else a  # lists are accepted as before
        assert h.push(t, a_in) == _reference_push(ref, t, a, 0.05)
        if i == 150:
            h.clear()
            ref.clear()
    t_arr, a_arr = h.arrays()
    np.testing.assert_array_equal(t_arr, [t for t, _ in ref[-6:]])
    np.testing.assert_array_equal(a_arr, np.stack([a for _, a in ref[-6:]]))


def _history(seed: int, n: int = 8) -> FingerHistory:
    rng = np.random.default_rng(seed)
    h = FingerHistory(maxlen=n)
    base = rng.uniform(10, 60, 4)
    for i in range(n):
        h.push(i / 30.0, base + i * rng.uniform(0.5, 2.0, 4))
    return h


def test_fits_are_reused_for_unchanged_histories_and_redone_after_a_push(hand):
    cfg = hand.temporal.continuation
    hs = [_history(1), _history(2, 3), _history(3)]
    ratios = [0.75, 0.66, 0.66]
    first = fit_fingers([h.arrays() for h in hs], cfg, ratios)
    again = fit_fingers([h.arrays() for h in hs], cfg, ratios)
    assert [a is b for a, b in zip(first, again, strict=True)] == [True] * 3  # the cached fits
    fresh = cont._fit_fingers([tuple(np.array(x) for x in h.arrays()) for h in hs], cfg, ratios)
    for a, b in zip(first, fresh, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(a.coef, b.coef)
            assert (a.method, a.reason, a.t0_s, a.scale_s) == (b.method, b.reason, b.t0_s, b.scale_s)
    t, arr = hs[0].arrays()
    assert not t.flags.writeable and not arr.flags.writeable
    assert hs[0].push(1.0, arr[-1] + 5.0)
    after = fit_fingers([h.arrays() for h in hs], cfg, ratios)
    assert after[0] is not first[0]  # refitted (the whole call is the cache key) ...
    np.testing.assert_array_equal(after[2].coef, first[2].coef)  # ... with the same fit for the others
    assert after[0].t_last_s == 1.0
    # writable arrays (any other caller) are never served from the cache
    mine = [tuple(np.array(x) for x in h.arrays()) for h in hs]
    assert fit_fingers(mine, cfg, ratios)[2] is not after[2]


def test_history_push_edge_cases_match_the_numpy_semantics():
    for tol in (0.5, 0.05):
        h, ref = FingerHistory(maxlen=8, equal_tol_deg=tol), []
        a = np.array([10.0, 0.0, 20.0, 13.0])
        steps = [0.0, tol, tol * 1.0000001, -tol, 2 * tol, 0.0, np.nan, np.inf, -np.inf]
        for i, d in enumerate(steps):
            for col in range(4):
                b = a.copy()
                b[col] += d
                t = 0.1 * (4 * i + col)
                assert h.push(t, b) == _reference_push(ref, t, b, tol), (tol, d, col)
                a = ref[-1][1] if ref else a
        assert not h.push(float("nan"), a + 10) and not _reference_push(ref, float("nan"), a + 10, tol)
        np.testing.assert_array_equal(h.arrays()[1], np.stack([x for _, x in ref[-8:]]))
