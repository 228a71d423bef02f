"""§6 shadow space: capsule shadows (vectorised vs brute force), Table 2.5 decisions, pattern-4 ray projection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from glovedrv.ik.points import PointIk
from glovedrv.kinematics import HandGeometry, forward
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.profile.models import ContinuationSettings
from glovedrv.synergy import grasp_pose
from glovedrv.temporal.continuation import fit_finger
from glovedrv.temporal.shadow import Capsules, ShadowModel, View, behind_palm, capsules, in_shadow, segment_distances

PROF = load_hand_profile("default_right")
CAM = load_camera_profile("webcam_640x480")
GEOM = HandGeometry.from_profile(PROF)
NEUTRAL = View(np.zeros((5, 4)), np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 350.0]))


def brute_distance(p, a, b, n=300):
    s = np.linspace(0, 1, n)
    ray = s[:, None] * p
    seg = a + s[:, None] * (b - a)
    d = np.linalg.norm(ray[:, None] - seg[None], axis=-1)
    i, j = np.unravel_index(np.argmin(d), d.shape)
    return d[i, j], s[i]


coord = st.floats(-60, 60, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(st.tuples(coord, coord, st.floats(200, 500)), st.tuples(coord, coord, st.floats(150, 450)),
       st.tuples(coord, coord, st.floats(150, 450)))
def test_segment_distance_matches_brute_force(p, a, b):
    p, a, b = (np.array(v) for v in (p, a, b))
    if np.linalg.norm(b - a) < 1.0:
        b = a + np.array([0.0, 5.0, 0.0])
    d, s = segment_distances(p[None], a[None], b[None])
    bd, _ = brute_distance(p, a, b)
    assert d[0, 0] <= bd + 1e-9  # the exact minimum is never above a sampled one
    assert d[0, 0] == pytest.approx(bd, abs=1.5)
    assert 0.0 <= s[0, 0] <= 1.0


def test_in_shadow_needs_the_phalanx_in_front():
    caps = Capsules(np.array([[-20.0, 0, 300]]), np.array([[20.0, 0, 300]]), np.array([8.0]), ((1, 0),))
    pts = np.array([[0.0, 0, 400],  # behind the phalanx on its ray: hidden
                    [0.0, 0, 250],  # in front of it: visible
                    [0.0, 20, 400],  # beside (ray passes 15 mm away at the phalanx depth): visible
                    [30.0, 0, 400]])  # ray passes 2.5 mm beyond the axis end, inside the rounded cap
    got = in_shadow(pts, caps)
    want = []
    for p in pts:  # brute force: some ray point in front of p within the radius of the axis
        s = np.linspace(0, 1 - 1e-6, 4000)[:, None] * p
        seg = caps.a[0] + np.linspace(0, 1, 400)[:, None] * (caps.b[0] - caps.a[0])
        want.append(bool(np.min(np.linalg.norm(s[:, None] - seg[None], axis=-1)) < 8.0))
    assert got.tolist() == want
    assert got.tolist() == [True, False, False, True]


def test_tip_behind_another_finger_is_in_its_shadow():
    joints = NEUTRAL.joints(GEOM)
    caps = capsules(joints, GEOM, exclude_row=2)
    centre = caps.centres[caps.ids.index((1, 1))]  # index finger's middle phalanx
    assert in_shadow(centre[None] * 1.15, caps)[0]  # farther along the same camera ray
    assert not in_shadow(centre[None] * 0.85, caps)[0]  # nearer the camera than it
    assert len(caps.ids) == 12 and all(r != 2 for r, _ in caps.ids)


def test_fist_tips_are_behind_the_palm_only_with_the_palm_occluder():
    fist = grasp_pose(PROF, 100.0, 80.0)
    view = View(fist, NEUTRAL.rotation, NEUTRAL.position_mm)
    tips = view.joints(GEOM)[1:, 3]
    assert behind_palm(tips, view, PROF).all()
    open_tips = NEUTRAL.joints(GEOM)[1:, 3]
    assert not behind_palm(open_tips, NEUTRAL, PROF).any()


def _fit_closing(row=2):
    t = np.arange(8) / 30.0
    pip = 20 + 150 * t
    a = np.stack([0.5 * pip + 5, np.zeros_like(t), pip, 2 / 3 * pip], axis=1)
    return t, a, fit_finger(t, a, ContinuationSettings(), 2 / 3)


class Stub(ShadowModel):
    """ShadowModel with a scripted inside test: ``rule(finger_pose (4,), now: bool) -> bool``."""

    def __init__(self, rule, ik=None):
        super().__init__(PROF, CAM, GEOM, ik=ik or (lambda r, q: None))
        self.rule = rule
        self._prev = None

    def step_many(self, fits, t_now, t_prev, now, prev, starts):
        self._prev = prev
        return super().step_many(fits, t_now, t_prev, now, prev, starts)

    def tips_inside(self, rows, view):
        return np.array([self.rule(view.pose_deg[r], view is not self._prev) for r in rows])

    def inside(self, row, finger_poses, view):
        return np.array([self.rule(p, view is not self._prev) for p in np.atleast_2d(finger_poses)])


def _views(a_prev):
    prev_pose = np.zeros((5, 4))
    prev_pose[2] = a_prev
    prev = View(prev_pose, NEUTRAL.rotation, NEUTRAL.position_mm)
    return NEUTRAL, prev


def test_pattern_1_keeps_the_pose_when_the_estimate_moves_back():
    t, a, fit = _fit_closing()
    now, prev = _views(a[-1])
    res = Stub(lambda p, now: True).step(2, fit, 8 / 30, 7 / 30, now, prev, a[0])
    assert res.pattern == 1 and res.action == "estimate" and res.angles_deg[2] > a[-1, 2]
    ahead = a[-1].copy()
    ahead[2] += 30  # the previous output was already past the estimate -> estimate moves back
    ahead[0] += 15
    _, prev2 = _views(ahead)
    res = Stub(lambda p, now: True).step(2, fit, 8 / 30, 7 / 30, now, prev2, a[0])
    assert res.action == "keep" and np.allclose(res.angles_deg, ahead)


def test_pattern_2_and_3():
    t, a, fit = _fit_closing()
    now, prev = _views(a[-1])
    res = Stub(lambda p, now: now).step(2, fit, 8 / 30, 7 / 30, now, prev, a[0])
    assert (res.pattern, res.action) == (2, "estimate")
    # pattern 3: the estimate left the shadow; only poses with PIP < 45 are inside -> latest such history time
    res = Stub(lambda p, now: not now or p[2] < 45).step(2, fit, 8 / 30, 7 / 30, now, prev, a[0])
    assert res.pattern == 3 and res.action == "history"
    assert res.angles_deg[2] < 45 and res.angles_deg[2] > 45 - 150 / 30 - 0.5


def test_pattern_4_reverse_ray_and_left_image():
    t, a, fit = _fit_closing()
    now, prev = _views(a[-1])
    back = fit.evaluate(7 / 30 - 1 / 30)
    res = Stub(lambda p, now: now and abs(p[2] - back[2]) < 1e-6).step(2, fit, 8 / 30, 7 / 30, now, prev, a[0])
    assert (res.pattern, res.action) == (4, "reverse")
    res = Stub(lambda p, now: False).step(2, fit, 8 / 30, 7 / 30, now, prev, a[0])
    assert (res.pattern, res.action) == (4, "left_image") and np.allclose(res.angles_deg, a[-1])


def test_ray_projection_targets_the_nearest_phalanx_ray_in_image_order():
    targets = []
    model = Stub(lambda p, v: False, ik=lambda r, q: targets.append(q) or None)
    prev_pose = grasp_pose(PROF, 30.0, 30.0)
    prev = View(prev_pose, NEUTRAL.rotation, NEUTRAL.position_mm)
    assert model.ray_projection(2, prev_pose[2], NEUTRAL, prev) is None
    assert len(targets) == 12  # every other finger's phalanx was tried
    f_prev = prev.joints(GEOM)[2, 3]
    caps = capsules(NEUTRAL.joints(GEOM), GEOM, 2)
    from glovedrv.geometry import project
    uv = project(np.vstack([f_prev, caps.centres]), *model.intr)
    dist_img = np.linalg.norm(uv[1:] - uv[0], axis=1)
    v = caps.centres[np.argmin(dist_img)]
    q_cam = (f_prev @ v) / (v @ v) * v
    q_hand = NEUTRAL.rotation.T @ (q_cam - NEUTRAL.position_mm)
    assert np.allclose(targets[0], q_hand)
    tried = []  # which phalanx ray each target lies on, in the order tried
    for q in targets:
        qc = NEUTRAL.rotation @ q + NEUTRAL.position_mm
        cosines = caps.centres @ qc / np.linalg.norm(caps.centres, axis=1) / np.linalg.norm(qc)
        tried.append(int(np.argmax(cosines)))
    assert sorted(tried) == list(range(12))
    assert np.all(np.diff(dist_img[tried]) >= -1e-9)  # nearest in the image first


def test_ray_projection_with_the_point_ik_accepts_a_reachable_point():
    model = ShadowModel(PROF, CAM, GEOM, ik=PointIk(PROF, GEOM))
    prev_pose = grasp_pose(PROF, np.array([10.0, 60.0, 10.0, 10.0]), 30.0)
    prev = View(prev_pose, NEUTRAL.rotation, NEUTRAL.position_mm)
    sol = model.ray_projection(2, prev_pose[2], NEUTRAL, prev)
    assert sol is not None
    pose = NEUTRAL.pose_deg.copy()
    pose[2] = sol
    assert np.all(np.isfinite(sol))
    tip = forward(pose, GEOM)[2, 3]
    assert np.linalg.norm(tip) > 0


def test_pattern_4_without_ray_projection_keeps_the_previous_pose():
    t, a, fit = _fit_closing()
    now, prev = _views(a[-1])
    model = Stub(lambda p, now: False)
    model.cfg = PROF.temporal.shadow.model_copy(update={"ray_projection": False})
    res = model.step(2, fit, 8 / 30, 7 / 30, now, prev, a[0])
    assert (res.pattern, res.action) == (4, "keep") and np.allclose(res.angles_deg, a[-1])
