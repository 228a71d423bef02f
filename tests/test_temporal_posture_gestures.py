"""The posture prior's gesture family and its hidden-tip conditioning (docs/temporal.md, "The library")."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.features.silhouette import silhouette_features
from glovedrv.joints import MP_FLEX, PIP
from glovedrv.kinematics import HandGeometry
from glovedrv.limits import JointLimits
from glovedrv.pose import WristPose
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.render import RenderOptions, SyntheticCamera
from glovedrv.synergy import finger_flexion_pct
from glovedrv.temporal.posture import (
    FAMILY_NAMES,
    FAMILY_SHARES,
    HIDDEN_GRID_PCT,
    LIBRARY_SIZE,
    RENDER_SIZE,
    PostureModel,
    PostureStrategy,
    build_posture_model,
    geometry_key,
    grasp_library,
    hidden_curve,
    library_families,
)
from glovedrv.types import Features, MarkerPose, SilhouetteFeatures

PROF = load_hand_profile("default_right")
CAM = load_camera_profile("webcam_640x480")
GEOM = HandGeometry.from_profile(PROF)
GESTURE = FAMILY_NAMES.index("gesture")


@pytest.fixture(scope="module")
def library():
    n, seed = 30_000, 4
    return grasp_library(PROF, n, seed=seed), library_families(n, seed=seed)


def test_families_come_in_the_stated_shares(library):
    _, fam = library
    shares = np.bincount(fam, minlength=3)[:3] / len(fam)
    want = np.asarray(FAMILY_SHARES) / sum(FAMILY_SHARES)
    assert np.allclose(shares, want, atol=0.01)  # binomial sd at n = 30 000 is < 0.003
    assert shares[GESTURE] > 0.3


def test_gestures_are_the_14_mixed_patterns_near_the_range_ends(library):
    a, fam = library
    flex = finger_flexion_pct(a[fam == GESTURE], PROF)  # (G, 4) %
    assert np.mean((flex < 30) | (flex > 60)) > 0.97  # extended or folded, rarely in between
    folded = a[fam == GESTURE][:, 1:][flex > 60]
    assert np.median(folded[:, PIP]) > 85 and np.median(folded[:, MP_FLEX]) > 75  # near the limits (100, 90)
    ext = flex < 45
    pattern = (ext * (1 << np.arange(4))).sum(axis=1)
    counts = np.bincount(pattern, minlength=16)
    assert counts[0] == 0 and counts[15] == 0  # all folded / all extended belong to the grasps
    share = counts[1:15] / counts.sum()
    assert np.all(np.abs(share - 1 / 14) < 0.015)  # uniform over the mixed patterns
    # the grasp families keep neighbours together; the gestures do not
    syn = finger_flexion_pct(a[fam == 0], PROF)
    assert np.corrcoef(syn.T)[1, 2] > 0.8 > abs(np.corrcoef(flex.T)[1, 2])


def test_library_is_deterministic_and_within_limits(library):
    a, fam = library
    again = grasp_library(PROF, 30_000, seed=4)
    assert np.array_equal(a, again)
    assert np.array_equal(fam, library_families(30_000, seed=4))
    assert np.allclose(JointLimits.from_profile(PROF).clamp(a), a)
    assert not np.array_equal(a[:100], grasp_library(PROF, 100, seed=5))


def test_a_library_change_changes_the_cache_key():
    key = geometry_key(PROF, LIBRARY_SIZE, 20121)
    assert key != "ae0a5a96b4de5a45"  # the key of the grasp-only library (v3) cached before the gestures
    assert key != geometry_key(PROF, LIBRARY_SIZE, 20121, family_shares=(0.45, 0.35, 0.20))
    assert key == geometry_key(PROF, LIBRARY_SIZE, 20121, family_shares=FAMILY_SHARES)


def test_hidden_curve_from_samples():
    rng = np.random.default_rng(2)
    flex = rng.uniform(0, 60, (4000, 5))  # nothing beyond 60 %: those bins stay at the prior 0.5
    vis = np.where(flex < 20, 1.0, 0.0)
    c = hidden_curve(flex, vis)
    assert c.shape == (5, len(HIDDEN_GRID_PCT))
    assert np.all(c[:, HIDDEN_GRID_PCT <= 15] < 0.05) and np.all(c[:, (HIDDEN_GRID_PCT >= 25) & (HIDDEN_GRID_PCT <= 60)]
                                                                  > 0.95)
    assert np.allclose(c[:, HIDDEN_GRID_PCT >= 65], 0.5)


@pytest.fixture(scope="module")
def model():
    return build_posture_model(PROF, CAM, n=3000, seed=3)


def test_model_has_a_visibility_curve_and_round_trips(model, tmp_path):
    hp = model.hidden_p
    assert hp is not None and hp.shape == (5, len(HIDDEN_GRID_PCT))
    assert np.all(hp[1:, 0] < 0.2) and np.all(hp[1:, -1] > 0.8)  # extended tips show, fists hide them
    model.save(tmp_path / "m.npz")
    back = PostureModel.load(tmp_path / "m.npz")
    assert np.array_equal(back.hidden_p, hp)
    PostureModel(model.angles_deg, model.features, "old").save(tmp_path / "old.npz")
    assert PostureModel.load(tmp_path / "old.npz").hidden_p is None  # models saved before it still load


SCISSORS = np.array([[55, 40, 40, 40], [5, 8, 5, 3], [5, -6, 5, 3], [82, 0, 95, 60], [84, 0, 92, 58]], float)


def scissors_ctx():
    """A frame of a V / scissors hand: index and middle seen extended, ring and little folded and hidden."""
    sc = SyntheticCamera(PROF, CAM, RenderOptions(markers=True))
    wrist = WristPose((0.0, 0.0, 350.0), (0.0, 0.0, 0.0))
    lens = sc.lens_for(RENDER_SIZE)
    mask = sc.render_silhouette(SCISSORS, wrist, RENDER_SIZE)
    f = silhouette_features(mask, wrist.rotation_matrix(), wrist.position_mm,
                            np.asarray(PROF.markers.aruco.center_mm, float), lens.fx, lens.fy, lens.cx, lens.cy)
    sil = SilhouetteFeatures(0, 0, float(f.area_mm2), 0, 0, float(f.perimeter_mm), 0, 0, float(f.aspect))
    marker = MarkerPose(wrist.rotation_matrix(), np.array(wrist.position_mm), np.zeros((4, 2)))
    vis = np.array([True, True, True, False, False])
    feat = Features(0, 0, (640, 480), marker, np.zeros((5, 2)), vis, sil)
    answers = {r: FingerAnswer(SCISSORS[r], "ik", 0.9) for r in (0, 1, 2)}
    return EstimationContext(feat, PROF, GEOM, CAM, answers, (), None, {}, wrist)


def test_a_scissors_query_folds_the_hidden_ring_and_little(model):
    ctx = scissors_ctx()
    got = PostureStrategy(PROF, model, k=16).estimate(ctx, [3, 4])
    for r in (3, 4):
        assert got[r].source == "posture"
        assert got[r].angles_deg[PIP] > 60 and got[r].angles_deg[MP_FLEX] > 50, got[r].angles_deg
    # the hidden-tip condition is what rules out extended neighbours: without the curve the answer is lower
    plain = PostureStrategy(PROF, PostureModel(model.angles_deg, model.features, "plain"), k=16).estimate(ctx, [3, 4])
    flex = [finger_flexion_pct(np.broadcast_to(d[r].angles_deg, (5, 4)), PROF)[r - 1] for d in (got, plain)
            for r in (3, 4)]
    assert np.mean(flex[:2]) > np.mean(flex[2:])


def test_a_seen_but_unsolved_tip_is_queried_as_visible(model):
    ctx = scissors_ctx()
    strat = PostureStrategy(PROF, model)
    answered = (0, 1, 2)
    q = strat.query_vector(ctx, answered)
    assert q is not None and len(q) == strat._tree(answered).data.shape[1]
    hidden_q = q[-2:]
    vis = ctx.features.tip_visible.copy()
    vis[4] = True  # little seen, no IK answer: its column asks for a posture that shows the tip
    ctx2 = EstimationContext(Features(0, 0, (640, 480), ctx.features.marker, np.zeros((5, 2)), vis,
                                      ctx.features.silhouette), PROF, GEOM, CAM, ctx.answers, (), None, {}, ctx.wrist)
    q2 = strat.query_vector(ctx2, answered)
    assert q2[-2] == hidden_q[0] > 0 and q2[-1] == 0.0
