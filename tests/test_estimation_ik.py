"""IK for visible fingers: the 3-D tip on the ray, the closed-form solver, CCD, the thumb."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from glovedrv.geometry import hand_rotation, project, to_camera
from glovedrv.ik import fingers as ik
from glovedrv.ik.thumb import ThumbModel, thumb_frames, thumb_tip_base
from glovedrv.kinematics import HandGeometry, dh_thumb_base, forward
from glovedrv.limits import clamp
from glovedrv.synergy import ThumbSynergy, grasp_pose, real_cubic_roots, thumb_from_total

ROWS = np.arange(1, 5)


def tips_px(angles, geom, rot, pos, cam):
    k = cam.intrinsics
    return project(to_camera(forward(angles, geom)[:, 3], rot, pos), k.fx, k.fy, k.cx, k.cy)


def random_views(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (rng, hand_rotation(rng.uniform(-25, 25, 3)),
               np.array([rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(280, 450)]))


def test_goal_and_closed_form_recover_synergy_poses_from_pixels(hand, geom, camera):
    model = ik.FingerModel.from_profile(hand, geom)
    errs = []
    for rng, rot, pos in random_views(60, 1):
        a = grasp_pose(hand, rng.uniform(0, 70, 4), 30.0, abd=rng.uniform(-10, 10, 4))
        px = tips_px(a, geom, rot, pos, camera)
        o, d = ik.rays_to_base(ik.pixel_rays_cam(px[1:], camera), rot, pos, geom, ROWS)
        goal = ik.select_goal(model, ROWS - 1, o, d)
        ang, err = ik.solve_analytic(model, ROWS - 1, goal.point)
        assert np.all(err < 1.0)
        errs.append(np.abs(ang - a[1:]).max(axis=1))
    errs = np.concatenate(errs)
    assert np.median(errs) < 0.05
    assert np.mean(errs < 1.0) > 0.95  # the rest: genuine depth ambiguities (two crossings)


def test_previous_tip_breaks_ties_and_miss_reports_distance(hand, geom, camera):
    model = ik.FingerModel.from_profile(hand, geom)
    rot, pos = hand_rotation((0, 0, 0)), np.array([0.0, 0.0, 350.0])
    longer = dataclasses.replace(geom, lengths=geom.lengths * 1.06)  # a real finger 6 % longer, extended
    a = grasp_pose(hand, 0.0, 30.0)
    px = tips_px(a, longer, rot, pos, camera)
    o, d = ik.rays_to_base(ik.pixel_rays_cam(px[1:], camera), rot, pos, geom, ROWS)
    goal = ik.select_goal(model, ROWS - 1, o, d)
    assert not goal.hit.any() and np.all(goal.miss_mm > 1.0)
    ang, _ = ik.solve_analytic(model, ROWS - 1, goal.point)
    assert np.abs(ang[:, [0, 2, 3]]).max() < 8.0  # still read as (nearly) straight
    prev = grasp_pose(hand, 0.0, 30.0)[1:]
    g2 = ik.select_goal(model, ROWS - 1, o, d, prev)
    assert np.allclose(g2.point, goal.point)


def test_scalar_closed_form_equals_vectorised(hand, geom):
    model = ik.FingerModel.from_profile(hand, geom)
    rng = np.random.default_rng(2)
    for _ in range(100):
        a = clamp(grasp_pose(hand, rng.uniform(0, 100, 4), 30.0, abd=rng.uniform(-20, 20, 4)), hand)[1:]
        g = ik.finger_tip_base(a, model.lengths) + rng.normal(0, 4, (4, 3))
        ang, err = ik.solve_analytic(model, np.arange(4), g)
        for f in range(4):
            a1, e1 = ik.solve_analytic1(model, f, *g[f])
            assert np.allclose(a1, ang[f], atol=1e-9) and abs(e1 - err[f]) < 1e-9


def test_ccd_reaches_reachable_goals_within_limits(hand, geom):
    model = ik.FingerModel.from_profile(hand, geom)
    rng = np.random.default_rng(3)
    a = clamp(grasp_pose(hand, rng.uniform(0, 90, (50, 4)), 30.0, abd=rng.uniform(-15, 15, (50, 4))), hand)
    a = a[:, 1:].reshape(-1, 4)
    idx = np.tile(np.arange(4), 50)
    goal = ik.finger_tip_base(a, model.lengths[idx])
    start_err = np.linalg.norm(ik.finger_tip_base(np.zeros((len(idx), 4)), model.lengths[idx]) - goal, axis=1)
    ang, err, iters = ik.solve_ccd(model, idx, goal, max_iter=200, tol_mm=0.1)
    assert np.all(err <= start_err + 1e-9)  # "undo when worse": never ends worse than it started
    assert np.median(err) < 0.1 and np.mean(err < 1.0) > 0.9
    assert np.all(ang >= model.lo[idx] - 1e-9) and np.all(ang <= model.hi[idx] + 1e-9)
    lo, hi = model.abd_bounds(ang[:, 0], idx)
    assert np.all(ang[:, 1] >= lo - 1e-9) and np.all(ang[:, 1] <= hi + 1e-9)
    assert np.allclose(ang[:, 3], np.clip(model.k_dip * ang[:, 2], 0, 80))  # DIP follows PIP (eq. 2.2)


def test_left_hand_ik_mirrors_the_right(hand, left_hand, camera):
    g_r, g_l = HandGeometry.from_profile(hand), HandGeometry.from_profile(left_hand)
    m_r, m_l = ik.FingerModel.from_profile(hand, g_r), ik.FingerModel.from_profile(left_hand, g_l)
    a = grasp_pose(hand, np.array([10.0, 30, 20, 40]), 30.0, abd=np.array([5.0, -3, 2, 8]))
    rot, pos = hand_rotation((5, -10, 3)), np.array([10.0, -5.0, 330.0])
    out = []
    for g, m in ((g_r, m_r), (g_l, m_l)):
        px = tips_px(a, g, rot, pos, camera)
        o, d = ik.rays_to_base(ik.pixel_rays_cam(px[1:], camera), rot, pos, g, ROWS)
        out.append(ik.solve_analytic(m, ROWS - 1, ik.select_goal(m, ROWS - 1, o, d).point)[0])
    assert np.allclose(out[0], a[1:], atol=0.05) and np.allclose(out[1], a[1:], atol=0.05)


def test_left_thumb_ik_mirrors_the_right(hand, left_hand, camera):
    full = grasp_pose(hand, 30.0, 35.0)
    full[0, 1] = 25.0
    rot, pos = hand_rotation((-5, 8, 2)), np.array([0.0, 20.0, 330.0])
    for prof in (hand, left_hand):
        g = HandGeometry.from_profile(prof)
        r = ThumbModel(prof, g).solve_pixel(tips_px(full, g, rot, pos, camera)[0], rot, pos, camera)
        assert np.allclose(r.angles_deg, full[0], atol=0.05)


def test_cubic_roots_and_eq_4_7(hand):
    for coeffs in ([1, -6, 11, -6], [2, 0, -1, 0.3], [0, 1, -3, 2], [1, 0, 0, -8], [0, 0, 2, -1]):
        mine = sorted(real_cubic_roots(*coeffs))
        ref = sorted(r.real for r in np.roots(coeffs) if abs(r.imag) < 1e-9)
        assert np.allclose(mine, ref, atol=1e-7)
    syn = ThumbSynergy.from_profile(hand)
    for t in np.linspace(0, 230, 47):
        j = thumb_from_total(syn, float(t))
        reachable = min(float(t), syn.total1(90.0))  # the placeholder cubics top out at 229.998
        assert 0 <= j[0] <= 90 and abs(j[0] + j[2] + j[3] - reachable) < 0.01
        assert abs(j[3] - syn.k_ip * j[2]) < 1e-9  # eq. 2.3
        full = grasp_pose(hand, 0.0, j[0])[0]  # the same synergies as the pose generator
        assert np.allclose(full, j, atol=1e-6)
    assert thumb_from_total(syn, 500.0)[0] == pytest.approx(90.0, abs=0.01)  # out of range: clamped


def test_thumb_chain_and_visible_thumb_ik(hand, geom, camera):
    a = np.array([40.0, 20.0, 25.0, 33.3])
    assert np.allclose(thumb_frames(a, geom.lengths[0])[0][4], dh_thumb_base(a, geom.lengths[0])[3])
    assert np.allclose(thumb_tip_base(a, geom.lengths[0]), dh_thumb_base(a, geom.lengths[0])[3])
    tm = ThumbModel(hand, geom)
    good, on_ray = [], []
    for rng, rot, pos in random_views(40, 4):
        full = grasp_pose(hand, 30.0, rng.uniform(0, 90))
        full[0, 1] = rng.uniform(0, 60)
        px = tips_px(full, geom, rot, pos, camera)[0]
        r = tm.solve_pixel(px, rot, pos, camera)
        on_ray.append(r.residual_px < 1.0)
        good.append(np.abs(r.angles_deg - full[0]).max() < 1.0)
        assert np.all(r.angles_deg >= tm.syn.lo - 1e-9) and np.all(r.angles_deg <= tm.syn.hi + 1e-9)
    assert np.mean(on_ray) > 0.9  # the rest stall at a joint limit, a pixel or two off
    assert np.mean(good) > 0.8  # and some are the other of two thumb poses with the same tip pixel


def test_thumb_newton_and_ccd_reach_a_goal(hand, geom):
    tm = ThumbModel(hand, geom)
    target = np.array([50.0, 30.0, 30.0, 40.0])
    goal = thumb_tip_base(target, geom.lengths[0])
    for solver in (tm.solve_newton, tm.solve_ccd):
        ang, err = solver(goal, init_deg=np.array([20.0, 10.0, 10.0, 13.3]))
        assert err < 0.5
        assert abs(ang[3] - tm.syn.k_ip * ang[2]) < 1e-9
