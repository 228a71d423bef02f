"""Fused shadow-space path: the same Table 2.5 answers as the per-view reference code it
replaced, and the same strategy answers with or without ``after_frame`` (and never from a stale cache)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.geometry import hand_rotation
from glovedrv.joints import FINGERS
from glovedrv.kinematics import HandGeometry
from glovedrv.pose import WristPose
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.synergy import grasp_pose
from glovedrv.temporal.continuation import PAIR_X, PAIR_Y, SIDE, fit_finger
from glovedrv.temporal.shadow import PalmSlab, ShadowModel, ShadowResult, View, segment_distances
from glovedrv.temporal.strategies import ShadowStrategy, plus_settings
from glovedrv.types import Estimate, Features, FingerState, MarkerPose, SilhouetteFeatures

PROF = load_hand_profile("default_right")
CAM = load_camera_profile("webcam_640x480")
GEOM = HandGeometry.from_profile(PROF)
FPS = 30.0


# ---------------------------------------------------------------- the per-view code the fused path replaced

def _ref_tips_inside(m: ShadowModel, rows, view: View) -> np.ndarray:
    j = view.joints(m.geom)
    r = np.asarray(rows)
    a_all, b_all = j[:, :3].reshape(15, 3), j[:, 1:].reshape(15, 3)
    occ = np.stack([m._others[q] for q in r])
    if m.cfg.own_finger:
        occ = np.concatenate([occ, (r * 3)[:, None]], axis=1)
    tips = j[r, 3]
    dist, s = segment_distances(tips, a_all[occ], b_all[occ])
    inside = np.any((dist < m._radii[occ]) & (s < 1.0 - 1e-9), axis=1)
    if m.cfg.palm:
        inside |= PalmSlab(m.prof).behind(tips, view)
    return inside


def _ref_inside(m: ShadowModel, row: int, poses, view: View) -> np.ndarray:
    j = view.joints(m.geom)
    own = view.finger(m.geom, row, poses)
    occ = m._others[row]
    tips = own[:, 3]
    dist, s = segment_distances(tips, j[:, :3].reshape(15, 3)[occ], j[:, 1:].reshape(15, 3)[occ])
    inside = np.any((dist < m._radii[occ]) & (s < 1.0 - 1e-9), axis=1)
    if m.cfg.own_finger:
        d, s = segment_distances(tips, own[:, None, 0], own[:, None, 1])
        inside |= (d[:, 0] < m._radii[row * 3]) & (s[:, 0] < 1.0 - 1e-9)
    if m.cfg.palm:
        inside |= PalmSlab(m.prof).behind(tips, view)
    return inside


def reference_step_many(m: ShadowModel, fits, t_now, t_prev, now, prev, starts) -> dict[int, ShadowResult]:
    lim = m.limits
    rows = list(fits)
    in_now, in_prev = _ref_tips_inside(m, rows, now), _ref_tips_inside(m, rows, prev)
    out = {}
    for k, r in enumerate(rows):
        fit = fits[r]
        prev_pose = lim.clamp_finger(r, prev.pose_deg[r])
        est = now.pose_deg[r]
        if in_now[k] and in_prev[k]:
            cols = [PAIR_X, SIDE, PAIR_Y]
            step = est[cols] - prev_pose[cols]
            motion = prev_pose[cols] - np.asarray(starts[r], dtype=float)[cols]
            out[r] = ShadowResult(prev_pose, 1, "keep") if float(step @ motion) < 0.0 else \
                ShadowResult(est.copy(), 1, "estimate")
        elif in_now[k]:
            out[r] = ShadowResult(est.copy(), 2, "estimate")
        elif in_prev[k]:
            cands = lim.clamp_finger(r, fit.evaluate(fit.times_s[::-1]))
            ok = _ref_inside(m, r, cands, now)
            out[r] = ShadowResult(cands[int(np.argmax(ok))], 3, "history") if np.any(ok) else \
                ShadowResult(prev_pose, 3, "keep")
        else:
            back = lim.clamp_finger(r, fit.evaluate(t_prev - (t_now - t_prev)))
            if bool(_ref_inside(m, r, back[None], now)[0]):
                out[r] = ShadowResult(back, 4, "reverse")
            elif not m.cfg.ray_projection:
                out[r] = ShadowResult(prev_pose, 4, "keep")
            else:
                ray = m.ray_projection(r, prev_pose, now, prev)
                out[r] = ShadowResult(ray, 4, "ray") if ray is not None else ShadowResult(prev_pose, 4, "left_image")
    return out


def _same(a: dict[int, ShadowResult], b: dict[int, ShadowResult]) -> None:
    assert list(a) == list(b)
    for r in a:
        assert (a[r].pattern, a[r].action) == (b[r].pattern, b[r].action), r
        np.testing.assert_allclose(a[r].angles_deg, b[r].angles_deg, rtol=0, atol=1e-9)


# ---------------------------------------------------------------- model level: random scenes, all four patterns

def _scene(rng):
    """A hand closing towards a random grasp, a random wrist, several hidden fingers with their fits."""
    t = np.arange(8) / FPS
    pip0, pip1 = rng.uniform(0, 60), rng.uniform(40, 100)
    hist = np.stack([grasp_pose(PROF, pip0 + (pip1 - pip0) * s, rng.uniform(20, 80)) for s in np.linspace(0, 1, 8)])
    hist += rng.normal(0, 2.0, hist.shape)
    rows = sorted(rng.choice(5, size=rng.integers(1, 4), replace=False).tolist())
    fits = {r: fit_finger(t, hist[:, r], PROF.temporal.continuation, 0.7) for r in rows}
    rot = hand_rotation(tuple(rng.uniform(-40, 40, 3)))
    pos = np.array([rng.uniform(-30, 30), rng.uniform(-30, 30), rng.uniform(280, 420)])
    prev_pose = hist[-1].copy()
    now_pose = grasp_pose(PROF, pip1 + rng.uniform(-20, 20), rng.uniform(20, 80)) + rng.normal(0, 3.0, (5, 4))
    t_now, t_prev = 8 / FPS, 7 / FPS
    for r in rows:
        now_pose[r] = fits[r].evaluate(t_now)
    lim = ShadowModel(PROF, CAM, GEOM).limits
    now = View(lim.clamp(now_pose), rot @ hand_rotation((0, 0, rng.uniform(-3, 3))), pos + rng.normal(0, 2, 3))
    prev = View(prev_pose, rot, pos)
    return fits, t_now, t_prev, now, prev, {r: hist[0, r] for r in rows}


@pytest.mark.parametrize("plus", [False, True])
def test_fused_step_many_equals_the_per_view_reference(plus):
    co, sh = plus_settings(PROF) if plus else (None, PROF.temporal.shadow)
    m = ShadowModel(PROF, CAM, GEOM, settings=sh)
    rng = np.random.default_rng(7 if plus else 8)
    seen: set[tuple[int, str]] = set()
    for _ in range(150):
        fits, t_now, t_prev, now, prev, starts = _scene(rng)
        got = m.step_many(fits, t_now, t_prev, now, prev, starts)
        want = reference_step_many(m, fits, t_now, t_prev, View(now.pose_deg, now.rotation, now.position_mm),
                                   View(prev.pose_deg, prev.rotation, prev.position_mm), starts)
        _same(got, want)
        pre = m.tips_inside(range(5), View(prev.pose_deg, prev.rotation, prev.position_mm))
        _same(m.step_many(fits, t_now, t_prev, now, prev, starts, prev_inside=pre), want)  # after_frame's input
        seen |= {(v.pattern, v.action) for v in got.values()}
    assert {p for p, _ in seen} == {1, 2, 3, 4}, seen
    assert len(seen) >= 5, seen  # several actions, not only one per pattern


def test_fused_inside_tests_equal_the_reference_ones():
    m = ShadowModel(PROF, CAM, GEOM, settings=plus_settings(PROF)[1])
    rng = np.random.default_rng(3)
    for _ in range(30):
        fits, _, _, now, prev, _ = _scene(rng)
        for view in (now, prev):
            np.testing.assert_array_equal(m.tips_inside(range(5), view), _ref_tips_inside(m, range(5), view))
        poses = m.limits.clamp_finger(2, grasp_pose(PROF, 70.0, 50.0)[2] + rng.normal(0, 20, (9, 4)))
        np.testing.assert_array_equal(m.inside(2, poses, now), _ref_inside(m, 2, poses, now))


# ---------------------------------------------------------------- strategy level: after_frame changes nothing

WRIST_ROT = (5.0, -10.0, 3.0)


def _marker(i: int) -> MarkerPose:
    rot = (WRIST_ROT[0] + 0.3 * i, WRIST_ROT[1], WRIST_ROT[2])
    return MarkerPose(hand_rotation(rot), np.array([0.0, 10.0 + 0.2 * i, 330.0]), np.zeros((4, 2)))


def _truth(i: int) -> np.ndarray:
    """A hand opening and closing (period ~2 s), fingers phase-shifted."""
    a = np.empty((5, 4))
    for r in range(5):
        s = 0.5 - 0.5 * np.cos(2 * np.pi * i / 60 + 0.5 * r)
        a[r] = grasp_pose(PROF, 10 + 85 * s, 20 + 60 * s)[r]
    return a


def _hidden(i: int) -> list[int]:
    """Which tips the front end misses at frame i: flexed ones, and a blink now and then."""
    return [r for r in range(5) if (0.5 - 0.5 * np.cos(2 * np.pi * i / 60 + 0.5 * r)) > 0.7 or (i + r) % 23 == 0]


def _run(strategy_kinds, frames: int = 130, skip: int = 0):
    """Run a synthetic stream; each strategy in ``strategy_kinds`` is (instance, call_after_frame). The
    history is built from the first strategy's answers, so every instance sees the same inputs."""
    history: list[Estimate] = []
    outs: list[list[dict]] = [[] for _ in strategy_kinds]
    for i in range(frames):
        hid = _hidden(i)
        truth = _truth(i)
        vis = np.array([r not in hid for r in range(5)])
        feat = Features(i, int(i / FPS * 1e9), (640, 480), _marker(i), np.zeros((5, 2)), vis,
                        SilhouetteFeatures(0, 0, 1e4, 0, 0, 500.0, 0, 0, 1.5))
        answers = {r: FingerAnswer(truth[r], "ik", 1.0, {}) for r in range(5) if vis[r]}
        ctx = EstimationContext(feat, PROF, GEOM, CAM, answers, tuple(history[-30:]), None)
        for k, (s, _) in enumerate(strategy_kinds):
            outs[k].append(s.estimate(ctx, hid) if hid else {})
        angles = truth.copy()
        for r, a in outs[0][-1].items():
            angles[r] = a.angles_deg
        est = Estimate(i, feat.timestamp_ns, "right", angles, _marker(i).wrist(),
                       {f: FingerState(bool(vis[r]), "ik" if vis[r] else "shadow", 0.8) for r, f in enumerate(FINGERS)})
        history.append(est)
        for s, after in strategy_kinds:
            if after and not (skip and i % skip == 0):  # skip: some frames miss their after_frame call
                s.after_frame(tuple(history[-30:]))
    return outs


def _answers_equal(a: list[dict], b: list[dict]) -> int:
    n = 0
    for x, y in zip(a, b, strict=True):
        assert list(x) == list(y)
        for r in x:
            assert (x[r].source, x[r].extra) == (y[r].source, y[r].extra)
            assert x[r].confidence == pytest.approx(y[r].confidence, abs=1e-12)
            np.testing.assert_allclose(x[r].angles_deg, y[r].angles_deg, rtol=0, atol=1e-9)
            n += 1
    return n


def _make(plus: bool) -> ShadowStrategy:
    if plus:
        co, sh = plus_settings(PROF)
        return ShadowStrategy(PROF, CAM, GEOM, settings=co, shadow_settings=sh, name="shadow_plus")
    return ShadowStrategy(PROF, CAM, GEOM)


@pytest.mark.parametrize("plus", [False, True])
def test_after_frame_does_not_change_the_answers(plus):
    plain, prepared = _make(plus), _make(plus)
    calls = []
    orig = prepared.model.step_many

    asked = []
    orig_est = prepared.estimate

    def est_spy(ctx, fingers):
        asked.append(ctx.features.seq)
        return orig_est(ctx, fingers)

    def spy(*a, **k):
        calls.append((prepared._asked_seq, k.get("prev_inside") is not None))
        return orig(*a, **k)

    prepared.model.step_many = spy
    prepared.estimate = est_spy
    a, b = _run([(plain, False), (prepared, True)])
    n = _answers_equal(a, b)
    assert n > 40  # the motion exercises the strategy
    # the previous view is prepared after (and only after) a frame the strategy was asked about
    assert calls and all(got == (seq - 1 in asked) for seq, got in calls)
    assert sum(got for _, got in calls) > len(calls) // 2
    patterns = {x.extra["pattern"] for d in a for x in d.values()}
    assert len(patterns) >= 2, patterns


@pytest.mark.parametrize("plus", [False, True])
def test_answers_equal_the_reference_model_inside_the_strategy(plus):
    s = _make(plus)
    m = s.model
    orig = m.step_many
    checked = []

    def check(fits, t_now, t_prev, now, prev, starts, prev_inside=None):
        got = orig(fits, t_now, t_prev, now, prev, starts, prev_inside=prev_inside)
        _same(got, reference_step_many(m, fits, t_now, t_prev, View(now.pose_deg, now.rotation, now.position_mm),
                                       View(prev.pose_deg, prev.rotation, prev.position_mm), starts))
        checked.append(len(got))
        return got

    m.step_many = check
    _run([(s, True)], frames=100)
    assert sum(checked) > 30


def test_a_stale_prepared_view_is_never_used():
    plain, prepared = _make(True), _make(True)
    used = []
    orig = prepared.model.step_many

    def spy(*a, **k):
        used.append(k.get("prev_inside") is not None)
        return orig(*a, **k)

    prepared.model.step_many = spy
    a, b = _run([(plain, False), (prepared, True)], skip=3)  # the view prepared two frames ago is stale
    assert _answers_equal(a, b) > 40
    assert any(used) and not all(used)
    # directly: same seq / time but other angles -> not used; an equal copy -> used
    est = Estimate(5, int(5 / FPS * 1e9), "right", _truth(5), WristPose((0.0, 10.0, 330.0), WRIST_ROT),
                   {f: FingerState(True, "ik", 1.0) for f in FINGERS})
    prepared.after_frame((est,))
    assert prepared._cached_before(est) is None  # not asked about frame 5: nothing prepared (CPU)
    prepared._asked_seq = est.seq
    prepared.after_frame((est,))
    assert prepared._cached_before(est) is not None
    assert prepared._cached_before(replace(est)) is not None  # equal copy (another history object)
    assert prepared._cached_before(replace(est, angles_deg=est.angles_deg + 1.0)) is None
    assert prepared._cached_before(replace(est, seq=6)) is None
    assert prepared._cached_before(replace(est, wrist=WristPose((1.0, 10.0, 330.0), WRIST_ROT))) is None
    prepared.reset()
    assert prepared._cached_before(est) is None


# ---------------------------------------------------------------- plain-float fast paths

def test_hand_fk_and_float_fast_paths_are_bit_identical():
    from glovedrv.kinematics import HandFk, forward
    from glovedrv.limits import JointLimits

    rng = np.random.default_rng(5)
    for prof in (PROF, load_hand_profile("default_left")):
        geom = HandGeometry.from_profile(prof)
        fk, lim = HandFk(geom), JointLimits.from_profile(prof)
        for _ in range(200):
            a = lim.clamp(rng.uniform(lim.lo - 10, lim.hi + 10))
            np.testing.assert_array_equal(fk.hand(a), forward(a, geom))
            r = int(rng.integers(5))
            v = rng.uniform(lim.lo[r] - 30, lim.hi[r] + 30)
            if rng.random() < 0.2:
                v[rng.integers(4)] = np.nan
            np.testing.assert_array_equal(lim.clamp_finger(r, v), lim.clamp_finger(r, v[None])[0])
    t = np.arange(8) / FPS
    hist = np.cumsum(rng.normal(1.0, 2.0, (8, 4)), axis=0) + 20
    fit = fit_finger(t, hist, PROF.temporal.continuation, 0.7)
    for tt in (0.1, 0.26, 0.5, np.float64(0.3)):
        np.testing.assert_array_equal(fit.evaluate(tt), fit.evaluate(np.array([tt]))[0])
