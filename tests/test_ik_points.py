"""IK to a hand-frame point (shadow space's pattern 4) uses the visible-tip solvers and reaches the point."""

from __future__ import annotations

import numpy as np

from glovedrv.ik import fingers as ikf
from glovedrv.ik.points import PointIk
from glovedrv.ik.thumb import solve_thumb_analytic
from glovedrv.joints import T_IP, T_MP
from glovedrv.kinematics import forward
from glovedrv.limits import JointLimits


def _thumb_poses(limits: JointLimits, n: int, rng: np.random.Generator) -> np.ndarray:
    """Thumb poses with IP = k MP inside every range (the chain the closed form solves)."""
    lo, hi = limits.lo[0], limits.hi[0]
    mp_hi = min(hi[T_MP], hi[T_IP] / limits.ip_per_mp)
    a = rng.uniform(lo + 2.0, hi - 2.0, size=(n, 4))
    a[:, T_MP] = rng.uniform(lo[T_MP] + 1.0, mp_hi - 1.0, n)
    a[:, T_IP] = limits.ip_per_mp * a[:, T_MP]
    return a


def test_every_finger_reaches_a_reachable_hand_frame_point(hand, geom):
    ik = PointIk(hand, geom)
    limits = JointLimits.from_profile(hand)
    rng = np.random.default_rng(4)
    n = 60
    poses = np.tile(limits.mid, (n, 1, 1))
    poses[:, 0] = _thumb_poses(limits, n, rng)
    for r in range(1, 5):  # long fingers on the DIP = k PIP chain, MP and abduction well inside their ranges
        poses[:, r, 0] = rng.uniform(5.0, 60.0, n)
        poses[:, r, 1] = rng.uniform(-5.0, 5.0, n)
        poses[:, r, 2] = rng.uniform(5.0, 80.0, n)
        poses[:, r, 3] = hand.synergies.dip_per_pip * poses[:, r, 2]
    tips = forward(poses, geom)[:, :, 3]  # (n, 5, 3) hand frame
    for r in range(5):
        sol = ik.solve_many(r, tips[:, r])
        got = forward(np.where(np.arange(5)[None, :, None] == r, sol[:, None], poses), geom)[:, r, 3]
        assert np.linalg.norm(got - tips[:, r], axis=1).max() < 1e-6, r
        assert np.abs(sol - poses[:, r]).max() < 1e-5, r  # the chain's solution is unique here


def test_long_fingers_use_the_visible_tip_solver(hand, geom):
    ik = PointIk(hand, geom)
    rng = np.random.default_rng(9)
    for r in range(1, 5):
        targets = rng.normal(0.0, 40.0, size=(20, 3)) + geom.base_pos[r]
        goals_b = ikf.hand_to_base(targets, geom, np.full(20, r))
        want = [ikf.solve_analytic1(ik.fingers, r - 1, *g)[0] for g in goals_b.tolist()]
        assert np.allclose(ik.solve_many(r, targets), want, atol=1e-9)


def test_thumb_closed_form_clamps_and_reports_its_residual(hand, geom):
    limits = JointLimits.from_profile(hand)
    far = np.array([[0.0, 500.0, 0.0], [-80.0, -80.0, -80.0]])  # out of reach / behind the thumb's base
    ang, err = solve_thumb_analytic(limits, geom.lengths[0], far)
    assert np.all(ang >= limits.lo[0] - 1e-9) and np.all(ang <= limits.hi[0] + 1e-9)
    assert np.allclose(ang[:, T_IP], np.clip(limits.ip_per_mp * ang[:, T_MP], limits.lo[0, T_IP], limits.hi[0, T_IP]))
    assert np.all(err > 10.0)


def test_non_finite_targets_give_no_answer(hand, geom):
    ik = PointIk(hand, geom)
    out = ik.solve_many(2, np.array([[np.nan, 0.0, 0.0], [0.0, 90.0, 0.0]]))
    assert np.isnan(out[0]).all() and np.isfinite(out[1]).all()
    assert ik(0, np.array([np.inf, 0.0, 0.0])) is None
