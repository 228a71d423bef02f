"""The posture prior: library, a tiny rendered model, kNN answers and the sparse-region fallback."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.hookspecs import ComponentContext
from glovedrv.kinematics import HandGeometry
from glovedrv.limits import JointLimits
from glovedrv.pose import WristPose
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.synergy import finger_flexion_pct
from glovedrv.temporal.posture import (
    PostureModel,
    PostureStrategy,
    build_posture_model,
    grasp_library,
    make_posture_strategy,
)
from glovedrv.types import Features, MarkerPose, SilhouetteFeatures

PROF = load_hand_profile("default_right")
CAM = load_camera_profile("webcam_640x480")
GEOM = HandGeometry.from_profile(PROF)


@pytest.fixture(scope="module")
def model():
    return build_posture_model(PROF, CAM, n=400, seed=3)


def test_library_is_deterministic_within_limits_and_not_an_equal_split():
    a = grasp_library(PROF, 2000, seed=1)
    assert np.array_equal(a, grasp_library(PROF, 2000, seed=1))
    assert np.allclose(JointLimits.from_profile(PROF).clamp(a), a)
    flex = finger_flexion_pct(a, PROF)
    corr = np.corrcoef(flex.T)
    assert corr[1, 2] > corr[0, 3] > 0.0  # neighbours move together more than distant fingers
    assert np.median(np.ptp(flex, axis=1)) > 5.0  # fingers are not given equal flexion


def test_model_round_trip(model, tmp_path):
    assert model.features.shape == (len(model.angles_deg), 5) and len(model.angles_deg) > 350
    assert np.all(model.features[:, 0] > 0)
    model.save(tmp_path / "m.npz")
    back = PostureModel.load(tmp_path / "m.npz")
    assert np.array_equal(back.angles_deg, model.angles_deg) and back.geometry == model.geometry


def ctx_for(model, i, visible, answers):
    f = model.features[i]
    wrist = WristPose((0.0, 0.0, 350.0), (float(f[3]), float(f[4]), 0.0))
    marker = MarkerPose(wrist.rotation_matrix(), np.array(wrist.position_mm), np.zeros((4, 2)))
    sil = SilhouetteFeatures(0, 0, float(f[0]), 0, 0, float(f[1]), 0, 0, float(f[2]))
    feat = Features(0, 0, (640, 480), marker, np.zeros((5, 2)), np.asarray(visible), sil)
    return EstimationContext(feat, PROF, GEOM, CAM, answers, (), None)


class Const:
    name = "table"

    def __init__(self, value):
        self.value = value

    def estimate(self, ctx, fingers):
        return {r: FingerAnswer(np.full(4, self.value), "table", 0.4) for r in fingers}

    def reset(self):
        pass


def test_a_library_posture_is_recovered(model):
    strat = PostureStrategy(PROF, model, k=1, local_linear=False)
    i = 17
    truth = model.angles_deg[i]
    answers = {0: FingerAnswer(truth[0], "ik", 0.9), 1: FingerAnswer(truth[1], "ik", 0.9)}
    got = strat.estimate(ctx_for(model, i, [True, True, False, False, False], answers), [2, 3, 4])
    assert set(got) == {2, 3, 4}
    for r in (2, 3, 4):
        assert np.allclose(got[r].angles_deg, truth[r], atol=1e-6)  # its own features: distance 0
        assert got[r].source == "posture" and got[r].extra["prior_weight"] == pytest.approx(1.0)


def test_sparse_query_leans_on_the_fallback(model):
    strat = PostureStrategy(PROF, model, fallback=Const(33.0))
    c = ctx_for(model, 5, [False] * 5, {})
    far = c.features.silhouette.__class__(0, 0, 1e6, 0, 0, 1e5, 0, 0, 9.0)  # no posture looks like this
    c = EstimationContext(c.features.__class__(0, 0, (640, 480), c.features.marker, np.zeros((5, 2)),
                                               np.zeros(5, bool), far), PROF, GEOM, CAM, {}, (), None)
    got = strat.estimate(c, [1, 2])
    assert got[1].extra["prior_weight"] < 1e-3
    assert np.allclose(got[1].angles_deg, 33.0, atol=0.1)
    no_sil = EstimationContext(c.features.__class__(0, 0, (640, 480), None, np.zeros((5, 2)), np.zeros(5, bool),
                                                    None), PROF, GEOM, CAM, {}, (), None)
    assert strat.estimate(no_sil, [1]) == {}
    with pytest.raises(ValueError):
        PostureStrategy(PROF)


def test_a_named_fallback_is_the_pipelines_registered_strategy(model):
    """``fallback="table"`` (the registered factory's) leans on the strategy of that name in ``ctx.strategies``,
    the same answers as that strategy handed in; without one there the prior answers alone."""
    far = SilhouetteFeatures(0, 0, 1e6, 0, 0, 1e5, 0, 0, 9.0)  # no posture looks like this: the fallback decides
    c = ctx_for(model, 5, [False] * 5, {})
    c = EstimationContext(Features(0, 0, (640, 480), c.features.marker, np.zeros((5, 2)), np.zeros(5, bool), far),
                          PROF, GEOM, CAM, {}, (), None)
    given = PostureStrategy(PROF, model, fallback=Const(33.0)).estimate(c, [1, 2])
    named = PostureStrategy(PROF, model, fallback="table")
    got = named.estimate(dataclasses.replace(c, strategies={"table": Const(33.0)}), [1, 2])
    for r in (1, 2):
        np.testing.assert_array_equal(got[r].angles_deg, given[r].angles_deg)
    alone = named.estimate(c, [1, 2])  # no strategy named "table" in this context
    assert not np.allclose(alone[1].angles_deg, 33.0, atol=0.1)
    built = make_posture_strategy(ComponentContext(PROF, CAM, {"posture_model": model}))
    assert built.fallback == "table"  # found through the registered strategies, not built beside them
