"""The per-frame fast paths of glovedrv.temporal give what the straightforward code gives.

Each fast path (posture k-NN algebra, one-hand clamping, fast_replace) is compared with a plain
reference implementation written here, on random inputs, so a later "optimisation" that changes a
result fails.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import pytest

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.geometry import rotation_to_rpy_deg
from glovedrv.joints import CM_PALMAR, CM_RADIAL, MP_ABD, T_IP, T_MP
from glovedrv.kinematics import HandGeometry
from glovedrv.limits import JointLimits
from glovedrv.pose import WristPose
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.synergy import finger_flexion_pct
from glovedrv.temporal.posture import TOL, PostureModel, PostureStrategy, grasp_library
from glovedrv.temporal.util import fast_replace
from glovedrv.types import Features, MarkerPose, SilhouetteFeatures

PROF = load_hand_profile("default_right")
CAM = load_camera_profile("webcam_640x480")
GEOM = HandGeometry.from_profile(PROF)


# ---------------------------------------------------------------- posture: reference implementation


def reference_estimate(strat: PostureStrategy, ctx: EstimationContext, fingers):
    """The posture answer computed the plain way (all 20 columns, np.median, explicit regression)."""
    hidden = [r for r in fingers if r not in ctx.answers]
    vis = np.asarray(ctx.features.tip_visible, dtype=bool)
    answered = tuple(r for r in sorted(ctx.answers) if vis[r])
    sil, m = ctx.features.silhouette, ctx.features.marker
    roll, pitch, _ = rotation_to_rpy_deg(np.asarray(m.rotation))
    q = [np.log(sil.area_mm2) / TOL["log_area"], np.log(sil.perimeter_mm) / TOL["log_perimeter"],
         sil.aspect / TOL["aspect"], roll / TOL["roll_deg"], pitch / TOL["pitch_deg"]]
    for r in answered:
        a = np.asarray(ctx.answers[r].angles_deg, dtype=float)
        if r == 0:
            q += [a[[CM_PALMAR, T_MP, T_IP]].sum() / TOL["thumb_total_deg"], a[CM_RADIAL] / TOL["thumb_radial_deg"]]
        else:
            q += [finger_flexion_pct(np.broadcast_to(a, (5, 4)), PROF)[r - 1] / TOL["finger_flex_pct"],
                  a[MP_ABD] / TOL["finger_abd_deg"]]
    q = np.asarray(q, dtype=float)
    tree = strat._tree(answered)
    k = min(strat.k, strat.model.angles_deg.shape[0])
    dist, idx = tree.query(q, k=k)
    dist, idx = np.atleast_1d(dist), np.atleast_1d(idx)
    h = max(float(np.median(dist)), 1e-6)
    w = np.exp(-0.5 * (dist / h) ** 2)
    w /= w.sum()
    nb = strat.model.angles_deg[idx].reshape(len(idx), 20)
    mean = w @ nb
    spread = np.sqrt(w @ (nb - mean) ** 2).reshape(5, 4)
    est = mean
    if strat.aggregate == "median":
        est = np.empty(20)
        for c in range(20):
            o = np.argsort(nb[:, c])
            est[c] = nb[o[np.argmax(np.cumsum(w[o]) >= 0.5)], c]
    if strat.local_linear:
        x = tree.data[idx] - q
        xm = w @ x
        xc = x - xm
        wx = xc * w[:, None]
        beta = np.linalg.solve(wx.T @ xc + strat.ridge * np.eye(x.shape[1]), wx.T @ (nb - est))
        est = est - xm @ beta
    est = est.reshape(5, 4)
    w_post = float(np.exp(-0.5 * (dist.min() / strat.dense_distance) ** 2))
    fb = strat.fallback.estimate(ctx, hidden) if strat.fallback is not None else {}
    out = {}
    for r in hidden:
        conf = float(np.clip(w_post * np.exp(-spread[r].mean() / 15.0), 0.05, 0.9))
        a = JointLimits.from_profile(PROF).clamp_finger(r, est[r])
        if r in fb:
            a = w_post * a + (1.0 - w_post) * np.asarray(fb[r].angles_deg, dtype=float)
            conf = w_post * conf + (1.0 - w_post) * float(fb[r].confidence)
        out[r] = (a, conf, float(spread[r].mean()), w_post)
    return out


@pytest.fixture(scope="module")
def model():
    """A small model: library postures with synthetic features (no render needed for the algebra)."""
    rng = np.random.default_rng(5)
    a = grasp_library(PROF, 3000, seed=9)
    flex = finger_flexion_pct(a, PROF).sum(axis=1)
    area = 9000.0 * np.exp(-flex / 800.0 + rng.normal(0, 0.02, len(a)))
    perim = 360.0 * np.exp(-flex / 1500.0 + rng.normal(0, 0.02, len(a)))
    aspect = 1.5 - flex / 1000.0 + rng.normal(0, 0.05, len(a))
    feats = np.column_stack([area, perim, aspect, rng.uniform(-20, 20, len(a)), rng.uniform(-20, 20, len(a))])
    return PostureModel(a, feats, "test")


class Const:
    name = "table"

    def __init__(self, value):
        self.value = value

    def estimate(self, ctx, fingers):
        return {r: FingerAnswer(np.full(4, self.value), "table", 0.4) for r in fingers if r > 0}

    def reset(self):
        pass


def random_ctx(model, rng, wrist_given):
    i = int(rng.integers(len(model.angles_deg)))
    f = model.features[i] * np.r_[np.exp(rng.normal(0, 0.03, 2)), 1 + rng.normal(0, 0.03), 1, 1]
    wrist = WristPose((0.0, 0.0, 350.0), (float(f[3]), float(f[4]), float(rng.uniform(-20, 20))))
    marker = MarkerPose(wrist.rotation_matrix(), np.array(wrist.position_mm), np.zeros((4, 2)))
    sil = SilhouetteFeatures(0, 0, float(f[0]), 0, 0, float(f[1]), 0, 0, float(f[2]))
    vis = rng.random(5) < 0.5
    answers = {r: FingerAnswer(model.angles_deg[i, r] + rng.normal(0, 3, 4), "ik", 0.9) for r in range(5) if vis[r]}
    if rng.random() < 0.3 and not vis.all():  # an earlier strategy answered a hidden finger: not conditioned on
        r = int(np.flatnonzero(~vis)[0])
        answers[r] = FingerAnswer(np.full(4, 20.0), "shadow", 0.5)
    feat = Features(0, 0, (640, 480), marker, np.zeros((5, 2)), vis, sil)
    return EstimationContext(feat, PROF, GEOM, CAM, answers, (), None, {}, wrist if wrist_given else None)


@pytest.mark.parametrize("k,local_linear,aggregate", [(64, True, "median"), (7, True, "mean"), (1, False, "median"),
                                                      (33, False, "mean"), (1, True, "mean")])
def test_posture_fast_path_matches_the_reference(model, k, local_linear, aggregate):
    strat = PostureStrategy(PROF, model, k=k, local_linear=local_linear, aggregate=aggregate, fallback=Const(40.0))
    rng = np.random.default_rng(k)
    checked = 0
    for n in range(60):
        ctx = random_ctx(model, rng, wrist_given=n % 2 == 0)
        fingers = [r for r in range(5) if not ctx.features.tip_visible[r]]
        got, ref = strat.estimate(ctx, fingers), reference_estimate(strat, ctx, fingers)
        assert set(got) == set(ref)
        for r, (a, conf, spread, w_post) in ref.items():
            assert np.allclose(got[r].angles_deg, a, rtol=0, atol=1e-8), (r, got[r].angles_deg, a)
            assert got[r].confidence == pytest.approx(conf, abs=1e-12)
            assert got[r].extra["spread_deg"] == pytest.approx(spread, abs=1e-9)
            assert got[r].extra["prior_weight"] == pytest.approx(w_post, abs=1e-12)
            checked += 1
    assert checked > 50


# ---------------------------------------------------------------- clamping


def test_one_hand_clamp_equals_the_batch_rule():
    lim = JointLimits.from_profile(PROF)
    rng = np.random.default_rng(0)
    batch = rng.uniform(-60, 160, (3000, 5, 4))
    batch[::7, 2, 1] = np.nan
    batch[::11, 3, 0] = np.inf
    batch[::13, 1, 2] = -np.inf
    want = lim.clamp(batch.copy())  # (N, 5, 4): the vectorised rule
    for a, w in zip(batch, want, strict=True):
        got = lim.clamp(a.copy())  # (5, 4): the per-frame path
        assert np.array_equal(got, w)
    assert np.all(np.isfinite(want))


# ---------------------------------------------------------------- fast_replace


@dataclass(frozen=True)
class Plain:
    a: int
    b: np.ndarray
    c: dict = field(default_factory=dict)


@dataclass(frozen=True)
class WithPostInit:
    a: int

    def __post_init__(self):
        if self.a < 0:
            raise ValueError("a must be >= 0")


def test_fast_replace_is_dataclasses_replace():
    p = Plain(1, np.zeros(2), {"x": 1})
    q = fast_replace(p, a=2)
    assert q == dataclasses.replace(p, a=2) and q is not p and p.a == 1 and type(q) is Plain
    assert q.b is p.b and q.c is p.c  # a shallow copy, as dataclasses.replace
    with pytest.raises(dataclasses.FrozenInstanceError):
        q.a = 3  # type: ignore[misc]
    with pytest.raises(TypeError):
        fast_replace(p, nope=1)  # unknown field: dataclasses.replace's error
    with pytest.raises(ValueError):
        fast_replace(WithPostInit(1), a=-1)  # __post_init__ still runs
    ctx = EstimationContext(None, PROF, GEOM, CAM, {}, (), None)  # type: ignore[arg-type]
    assert fast_replace(ctx, answers={1: 2}) == dataclasses.replace(ctx, answers={1: 2})


# ---------------------------------------------------------------- palm slab


def reference_behind_palm(points_cam, view, prof):
    """The palm test computed face by face (the plain form of shadow.PalmSlab.behind)."""
    pts = np.atleast_2d(points_cam)
    rot = view.rotation
    o_h = -rot.T @ view.position_mm
    p_h = (pts - view.position_mm) @ rot
    poly = np.asarray(prof.palm.outline_mm, dtype=float) * ([-1.0, 1.0] if prof.hand == "left" else [1.0, 1.0])
    out = np.zeros(pts.shape[0], dtype=bool)
    for z0 in (prof.palm.back_z_mm, prof.palm.back_z_mm - prof.palm.thickness_mm):
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (z0 - o_h[2]) / (p_h[:, 2] - o_h[2])
        hit = o_h[None, :2] + s[:, None] * (p_h[:, :2] - o_h[None, :2])
        ok = np.isfinite(s) & (s > 0) & (s < 1.0 - 1e-9)
        xy = np.where(ok[:, None], hit, 0.0)
        x, y = xy[:, 0:1], xy[:, 1:2]
        x1, y1 = poly[:, 0][None], poly[:, 1][None]
        x2, y2 = np.roll(poly[:, 0], -1)[None], np.roll(poly[:, 1], -1)[None]
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        out |= ok & ((np.sum(((y1 > y) != (y2 > y)) & (x < xint), axis=1) % 2) == 1)
    return out


@pytest.mark.parametrize("hand", ["default_right", "default_left"])
def test_palm_slab_matches_the_face_by_face_test(hand):
    from glovedrv.temporal.shadow import PalmSlab, View, behind_palm

    prof = load_hand_profile(hand)
    slab = PalmSlab(prof)
    rng = np.random.default_rng(3)
    hits = 0
    for _ in range(40):
        w = WristPose(tuple(rng.uniform([-40, -40, 250], [40, 40, 450])), tuple(rng.uniform(-60, 60, 3)))
        view = View(np.zeros((5, 4)), w.rotation_matrix(), np.asarray(w.position_mm, dtype=float))
        pts = np.asarray(w.position_mm) + rng.normal(0, 60, (50, 3))  # points around the hand, both sides
        got, want = slab.behind(pts, view), reference_behind_palm(pts, view, prof)
        assert np.array_equal(got, want) and np.array_equal(behind_palm(pts, view, prof), want)
        hits += int(want.sum())
    assert 0 < hits < 40 * 50  # both outcomes occur
