"""The per-frame plain-Python paths agree with the vectorised / numpy code they replace."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.geometry import hand_rotation
from glovedrv.ik import fingers as ik
from glovedrv.ik.thumb import _solve_small
from glovedrv.kinematics import HandGeometry
from glovedrv.limits import JointLimits, clamp
from glovedrv.synergy import ThumbSynergy


@pytest.mark.parametrize("nonfinite", ["lower", "centre"])
def test_clamp_rows_equals_the_numpy_clamp(hand, nonfinite):
    limits = JointLimits.from_profile(hand)
    rng = np.random.default_rng(3)
    for _ in range(200):
        a = rng.uniform(-40, 140, (5, 4))
        a[rng.random((5, 4)) < 0.1] = np.nan
        ref = limits.clamp(a[None].copy(), nonfinite)[0]  # the vectorised path ((N, 5, 4))
        got = np.array(limits.clamp_rows(a.tolist(), nonfinite))
        assert np.array_equal(got, ref)
        assert np.array_equal(limits.clamp(a.copy(), nonfinite), ref)  # the (5, 4) fast path
        if nonfinite == "lower":
            assert np.allclose(got, clamp(np.nan_to_num(a, nan=-1e9), hand))  # NaN -> lower limit


def test_clamp_finger_fast_path_equals_the_vectorised_one(hand):
    limits = JointLimits.from_profile(hand)
    rng = np.random.default_rng(5)
    for _ in range(100):
        row = int(rng.integers(0, 5))
        a = rng.uniform(-40, 140, 4)
        a[rng.random(4) < 0.2] = np.inf
        assert np.array_equal(limits.clamp_finger(row, a), limits.clamp_finger(row, a[None])[0])
        assert np.array_equal(limits.clamp_finger(row, a), limits.clamp(np.tile(a, (5, 1)))[row])


@pytest.mark.parametrize("which", ["right", "left"])
def test_ray_caster_equals_the_vectorised_rays(which, hand, left_hand, camera):
    prof = hand if which == "right" else left_hand
    geom = HandGeometry.from_profile(prof)
    caster = ik.RayCaster(geom)
    rng = np.random.default_rng(4)
    for _ in range(50):
        rot = hand_rotation(rng.uniform(-30, 30, 3))
        pos = np.array([rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(250, 450)])
        rows = sorted(rng.choice(np.arange(1, 5), size=int(rng.integers(1, 5)), replace=False).tolist())
        px = rng.uniform([0, 0], [640, 480], (len(rows), 2))
        o_ref, d_ref = ik.rays_to_base(ik.pixel_rays_cam(px, camera), rot, pos, geom, np.array(rows))
        o, d = caster.rays(px, camera, rot, pos, rows)
        assert np.allclose(o, o_ref, atol=1e-9) and np.allclose(d, d_ref, atol=1e-12)
    distorted = camera.model_copy(update={"distortion": [0.05, -0.01, 0.0, 0.0, 0.0]})
    px = np.array([[100.0, 80.0], [500.0, 400.0]])
    o_ref, d_ref = ik.rays_to_base(ik.pixel_rays_cam(px, distorted), rot, pos, geom, np.array([1, 3]))
    o, d = caster.rays(px, distorted, rot, pos, [1, 3])
    assert np.allclose(o, o_ref) and np.allclose(d, d_ref)
    assert not np.allclose(d, caster.rays(px, camera, rot, pos, [1, 3])[1])  # the distortion is used


def test_small_solver_matches_numpy():
    rng = np.random.default_rng(5)
    for n in (2, 3):
        for _ in range(50):
            m = rng.normal(size=(n, n))
            h = m @ m.T + 0.05 * np.eye(n)
            b = rng.normal(size=n)
            assert np.allclose(_solve_small(h.tolist(), b.tolist()), np.linalg.solve(h, b), rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("radial_from_total", [False, True])
def test_scalar_thumb_clamp_equals_the_numpy_one(hand, radial_from_total):
    limits = JointLimits.from_profile(hand)
    rng = np.random.default_rng(6)
    a = rng.uniform(limits.lo[0] - 30.0, limits.hi[0] + 30.0, size=(300, 4))
    want = limits.clamp_thumb(a, radial_from_total)
    got = [limits.clamp_thumb1(row, radial_from_total) for row in a.tolist()]
    assert np.array_equal(np.array(got), want)
    assert np.all(want >= limits.lo[0]) and np.all(want <= limits.hi[0])
    assert np.allclose(want[:, 3], np.clip(hand.synergies.ip_per_mp * want[:, 2], limits.lo[0, 3], limits.hi[0, 3]))


def test_cm_from_total_uses_the_numeric_inverse_where_the_clamps_bite(hand):
    syn = ThumbSynergy.from_profile(hand)
    grid = np.linspace(float(syn.lo[0]), float(syn.hi[0]), 9001)
    tg = syn.total(grid)
    for t in np.linspace(tg.min(), tg.max(), 41):
        cm = syn.cm_from_total(float(t))
        assert abs(syn.total1(cm) - t) < 0.3
    assert syn.cm_from_total(-50.0) == pytest.approx(float(syn.lo[0]), abs=1e-6)  # below the span: clamped


def test_lookup1_rejects_a_wrong_number_of_keys():
    from glovedrv.estimation.tables import make_stack

    st = make_stack("total_flexion", ("thumb_total_deg",), (np.array([0.0, 100.0]),),
                    np.tile(np.linspace(1, 2, 3), (2, 1)), np.tile(np.linspace(1, 2, 3), (2, 1)),
                    np.ones((2, 3, 3)), np.ones((2, 3, 3)))
    assert st.lookup1(1.5, 1.5, 50.0)[0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="expected 1 keys"):
        st.lookup1(1.5, 1.5, 50.0, 0.0)
