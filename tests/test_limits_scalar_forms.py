"""The plain-float forms of the joint-limit rules (the per-frame paths) equal their vectorised forms exactly."""

from __future__ import annotations

import numpy as np

from glovedrv.ik.thumb import ThumbModel
from glovedrv.limits import JointLimits
from glovedrv.synergy import ThumbSynergy, poly, thumb_from_total, thumb_mp_from_cm


def test_abduction_bounds_on_plain_floats_equal_the_vectorised_rule(hand):
    lim = JointLimits.from_profile(hand)
    mp = np.random.default_rng(5).uniform(-10.0, 120.0, 400)
    for row in range(1, 5):
        lo, hi = lim.abduction_bounds(np.full(len(mp), row), mp)
        got = np.array([lim.abduction_bounds1(row, m) for m in mp.tolist()])
        np.testing.assert_array_equal(got, np.column_stack([lo, hi]))
        assert (hi - lo).min() < (lim.hi[row, 1] - lim.lo[row, 1])  # the narrowing bites somewhere in the sample


def test_thumb_couplings_on_plain_floats_equal_the_vectorised_ones(hand):
    lim = JointLimits.from_profile(hand)
    x = np.random.default_rng(6).uniform(-100.0, 400.0, 400)
    np.testing.assert_array_equal([lim.thumb_ip1(v) for v in x.tolist()], lim.thumb_ip(x))
    np.testing.assert_array_equal([lim.thumb_radial1(v) for v in x.tolist()], lim.thumb_radial(x))
    assert lim.thumb_ip(x).max() == lim.hi[0, 3] and lim.thumb_radial(x).min() == lim.lo[0, 1]  # both clamp here


def test_the_thumb_solvers_use_the_limits_couplings(hand, geom):
    syn, lim = ThumbSynergy.from_profile(hand), JointLimits.from_profile(hand)
    for t in np.linspace(-20.0, 260.0, 57):
        j = thumb_from_total(syn, float(t))
        assert j[3] == lim.thumb_ip1(j[2]) and j[1] == lim.thumb_radial1(j[0] + j[2] + j[3])
    tm = ThumbModel(hand, geom, radial="synergy")
    params = np.random.default_rng(7).uniform(0.0, 60.0, (50, 2))
    ang = tm.angles(params)
    np.testing.assert_array_equal(ang, [tm._angles1(*p) for p in params.tolist()])
    np.testing.assert_array_equal(ang, lim.clamp_thumb(ang, radial_from_total=True))  # already coupled


def test_the_thumb_mp_synergy_has_one_form_and_its_plain_float_path_equals_it(hand):
    syn = ThumbSynergy.from_profile(hand)
    cm = np.random.default_rng(8).uniform(-30.0, 150.0, 400)
    want = syn.mp(cm)
    np.testing.assert_array_equal([syn.mp1(v) for v in cm.tolist()], want)
    np.testing.assert_array_equal(thumb_mp_from_cm(hand, cm), want)
    lo, hi = hand.limits_deg.thumb.mp
    np.testing.assert_array_equal(want, np.clip(poly(hand.synergies.thumb_mp_from_cm, cm), lo, hi))  # eq. 4.6
    assert want.min() == lo or want.max() == hi  # the range clamps in this sample


def test_range_clips_equal_np_clip_on_the_limit_arrays_and_skip_the_narrowing(hand):
    lim = JointLimits.from_profile(hand)
    rng = np.random.default_rng(9)
    for row in range(5):
        a = rng.uniform(-60.0, 160.0, (50, 4))
        a[0, 1] = np.nan
        np.testing.assert_array_equal(lim.clip_ranges(row, a), np.clip(a, lim.lo[row], lim.hi[row]))
        for j in range(4):
            np.testing.assert_array_equal(lim.clip_joint(row, j, a[:, j]), np.clip(a[:, j], lim.lo[row, j],
                                                                                    lim.hi[row, j]))
            np.testing.assert_array_equal([lim.clip_joint1(row, j, v) for v in a[:, j].tolist()],
                                          lim.clip_joint(row, j, a[:, j]))
    bent = np.array([[90.0, lim.hi[2, 1], 40.0, 20.0]])  # MP past the narrowing's start, abduction at its maximum
    assert lim.clip_ranges(2, bent)[0, 1] == lim.hi[2, 1] > lim.clamp_finger(2, bent)[0, 1]
