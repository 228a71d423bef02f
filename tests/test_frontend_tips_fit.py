"""The tip stage's circle fit: the normal-equation solve gives lstsq's Kasa circle; degenerate input is None."""

from __future__ import annotations

import numpy as np

from glovedrv.features.tips import fit_circle


def kasa_lstsq(pts):
    m = pts.mean(axis=0)
    q = pts - m
    (d, e, f), *_ = np.linalg.lstsq(np.c_[q, np.ones(len(q))], -(q ** 2).sum(axis=1), rcond=None)
    cx, cy = -d / 2.0, -e / 2.0
    return cx + m[0], cy + m[1], np.sqrt(cx * cx + cy * cy - f)


def test_matches_lstsq_on_noisy_pixel_arcs():
    rng = np.random.default_rng(3)
    for _ in range(300):
        r, c = rng.uniform(2, 25), rng.uniform(0, 600, 2)
        a0, span = rng.uniform(0, 2 * np.pi), rng.uniform(0.3, 2 * np.pi)
        t = np.linspace(a0, a0 + span, int(rng.integers(8, 150)))
        pts = np.round(c + np.c_[np.cos(t), np.sin(t)] * r) + rng.normal(0, 0.2, (len(t), 2))
        got = fit_circle(pts)
        assert got is not None
        np.testing.assert_allclose(got, kasa_lstsq(pts), rtol=0, atol=1e-8)


def test_an_exact_circle_is_recovered():
    t = np.linspace(0.0, 2.0, 40)
    cx, cy, r = fit_circle(np.c_[30 + 7 * np.cos(t), -4 + 7 * np.sin(t)])
    assert abs(cx - 30) < 1e-9 and abs(cy + 4) < 1e-9 and abs(r - 7) < 1e-9


def test_collinear_or_repeated_points_are_none():
    x = np.arange(12.0)
    assert fit_circle(np.c_[x, 2 * x + 1]) is None
    assert fit_circle(np.full((9, 2), 5.0)) is None
    assert fit_circle(np.array([[0.0, 0.0], [1.0, 1.0]] * 5)) is None
