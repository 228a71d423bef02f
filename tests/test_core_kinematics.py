"""Forward kinematics: the DH chains against the closed forms (eq. 2.4, 2.5), the fast
path against the generic matrix product, limits (Table 2.2, eq. 2.1) and synergies."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.joints import CM_PALMAR, CM_RADIAL, DIP, MP_ABD, MP_FLEX, PIP, T_IP, T_MP
from glovedrv.kinematics import (
    HandGeometry,
    closed_form_finger_tip,
    closed_form_thumb_tip,
    dh_finger_tips_base,
    dh_thumb_base,
    forward,
    forward_reference,
)
from glovedrv.limits import clamp, limit_arrays
from glovedrv.synergy import fill_synergies, grasp_pose, thumb_total_deg

N = 5000


def _random_in_range(hand, n, seed=0):
    lo, hi = limit_arrays(hand)
    rng = np.random.default_rng(seed)
    return rng.uniform(lo, hi, size=(n, 5, 4))


def test_finger_dh_matches_closed_form_eq_2_4(hand, geom):
    a = _random_in_range(hand, N)[:, 1:]  # (N, 4 fingers, 4 joints)
    a[..., DIP] = 2.0 / 3.0 * a[..., PIP]
    tips = dh_finger_tips_base(a, geom.lengths[1:])[..., 3, :]
    cf = closed_form_finger_tip(a[..., MP_FLEX], a[..., MP_ABD], a[..., PIP], geom.lengths[1:])
    assert np.abs(tips - cf).max() < 1e-9


def test_thumb_dh_matches_closed_form_eq_2_5(hand, geom):
    a = _random_in_range(hand, N, seed=1)[:, 0]
    a[..., T_IP] = 4.0 / 3.0 * a[..., T_MP]
    tips = dh_thumb_base(a, geom.lengths[0])[..., 3, :]
    cf = closed_form_thumb_tip(a[..., CM_PALMAR], a[..., CM_RADIAL], a[..., T_MP], geom.lengths[0])
    assert np.abs(tips - cf).max() < 1e-9


def test_closed_form_detects_a_wrong_chain(hand, geom):
    """The comparison above can fail: a chain with a wrong length disagrees by millimetres."""
    a = _random_in_range(hand, 100, seed=2)[:, 1:]
    a[..., DIP] = 2.0 / 3.0 * a[..., PIP]
    wrong = geom.lengths[1:] * [1.0, 1.05, 1.0]
    tips = dh_finger_tips_base(a, wrong)[..., 3, :]
    cf = closed_form_finger_tip(a[..., MP_FLEX], a[..., MP_ABD], a[..., PIP], geom.lengths[1:])
    assert np.abs(tips - cf).max() > 0.5


@pytest.mark.parametrize("name", ["default_right", "default_left"])
def test_fast_forward_equals_generic_dh_product(name):
    from glovedrv.profile import load_hand_profile

    g = HandGeometry.from_profile(load_hand_profile(name))
    a = np.random.default_rng(3).uniform(-40, 110, size=(N, 5, 4))  # also outside the ranges
    assert np.abs(forward(a, g) - forward_reference(a, g)).max() < 1e-9


def test_float32_path_is_within_a_micrometre(hand, geom):
    a = _random_in_range(hand, 2000, seed=6)
    f32 = forward(a, geom, dtype=np.float32)
    assert f32.dtype == np.float32
    assert np.abs(f32 - forward_reference(a, geom)).max() < 1e-3


def test_segment_lengths_are_preserved(hand, geom):
    pts = forward(_random_in_range(hand, 500, seed=4), geom)
    seg = np.linalg.norm(np.diff(pts, axis=2), axis=-1)  # (N, 5, 3)
    assert np.allclose(seg, geom.lengths[None], atol=1e-9)


def test_straight_hand_points_up_and_flexion_goes_palmar(hand, geom):
    flat = np.zeros((5, 4))
    pts = forward(flat, geom)
    for f in range(1, 5):  # long fingers straight along +y (up to their splay)
        d = pts[f, 3] - pts[f, 0]
        assert d[1] > 0.95 * np.linalg.norm(d)
    bent = flat.copy()
    bent[1:, MP_FLEX] = 60
    assert np.all(forward(bent, geom)[1:, 3, 2] < pts[1:, 3, 2] - 20)  # tips move to -z (palm side)


def test_left_hand_is_the_mirror_of_the_right(hand, left_hand, geom):
    gl = HandGeometry.from_profile(left_hand)
    a = _random_in_range(hand, 200, seed=5)
    r, l = forward(a, geom), forward(a, gl)
    assert np.allclose(l * [-1, 1, 1], r, atol=1e-9)


def test_positive_abduction_moves_toward_the_thumb(geom):
    a = np.zeros((5, 4))
    a[1:, MP_ABD] = 20
    thumb_side = np.sign(geom.base_pos[0, 0])
    moved = forward(a, geom)[1:, 3, 0] - forward(np.zeros((5, 4)), geom)[1:, 3, 0]
    assert np.all(np.sign(moved) == thumb_side)


def test_forward_rejects_bad_shapes(geom):
    with pytest.raises(ValueError, match="shape"):
        forward(np.zeros((5, 3)), geom)


def test_clamp_to_table_2_2(hand):
    a = np.full((5, 4), 500.0)
    c = clamp(a, hand)
    lo, hi = limit_arrays(hand)
    assert np.all(c[:, [0, 2, 3]] <= hi[:, [0, 2, 3]])
    assert c[0, CM_PALMAR] == 90 and c[0, CM_RADIAL] == 60 and c[0, T_MP] == 60 and c[0, T_IP] == 80
    assert np.all(c[1:, PIP] == 100) and np.all(c[1:, DIP] == 80) and np.all(c[1:, MP_FLEX] == 90)
    c = clamp(np.full((5, 4), -500.0), hand)
    assert np.all(c == lo)


@pytest.mark.parametrize("mp,abd,expected", [(0, 25, 25), (60, 25, 25), (70, 25, 20), (90, 25, 10),
                                             (90, -25, -10), (80, 12, 12), (80, -30, -15)])
def test_abduction_narrowing_eq_2_1(hand, mp, abd, expected):
    a = np.zeros((5, 4))
    a[1:, MP_FLEX] = mp
    a[1:, MP_ABD] = abd
    assert np.allclose(clamp(a, hand)[1:, MP_ABD], expected)


def test_clamp_keeps_nan(hand):
    a = np.full((5, 4), np.nan)
    assert np.isnan(clamp(a, hand)).all()


def test_synergies_dip_and_ip(hand):
    a = np.zeros((7, 5, 4))
    a[..., 1:, PIP] = np.linspace(0, 100, 7)[:, None]
    a[..., 0, T_MP] = np.linspace(0, 60, 7)
    a[..., 1:, DIP] = np.nan
    a[..., 0, T_IP] = np.nan
    f = fill_synergies(a, hand)
    assert np.allclose(f[..., 1:, DIP], 2.0 / 3.0 * f[..., 1:, PIP])
    assert np.allclose(f[..., 0, T_IP], 4.0 / 3.0 * f[..., 0, T_MP])


def test_given_dip_is_kept(hand):
    a = np.zeros((5, 4))
    a[1:, PIP] = 60
    a[1:, DIP] = 5
    assert np.all(fill_synergies(a, hand)[1:, DIP] == 5)


def test_grasp_pose_follows_the_s_curve_and_stays_in_range(hand):
    pip = np.linspace(0, 100, 21)
    g = grasp_pose(hand, pip, np.linspace(0, 90, 21))
    mp = g[:, 1, MP_FLEX]
    assert mp[0] == pytest.approx(0, abs=1e-9) and mp[10] == pytest.approx(45, abs=1e-6)
    assert mp[-1] == pytest.approx(90, abs=1e-6)
    assert np.all(np.diff(mp) > 0)
    lo, hi = limit_arrays(hand)
    assert np.all(g >= lo - 1e-9) and np.all(g <= hi + 1e-9)
    t = thumb_total_deg(g)
    assert t[0] == pytest.approx(0) and 200 < t[-1] <= 230
