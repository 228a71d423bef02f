"""Per-finger outline evidence for hidden fingers (glovedrv.features.outline, glovedrv.temporal.outline)."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.features.frontend import FrontEnd
from glovedrv.kinematics import HandGeometry, finger_points, long_finger_points
from glovedrv.pose import Pose, WristPose
from glovedrv.profile.scale import scaled
from glovedrv.render.camera import SyntheticCamera
from glovedrv.temporal.outline import OutlineModel, OutlineSettings, OutlineStrategy
from glovedrv.types import Frame

WRIST = WristPose((0.0, 10.0, 380.0), (0.0, 0.0, 0.0))


def _pose(mp: float, pip: float, dip: float) -> np.ndarray:
    a = np.array([[20.0, 20.0, 10.0, 10.0]] + [[mp, 0.0, pip, dip]] * 4)
    return a


def _features(hand, camera, angles, render_hand=None):
    r = SyntheticCamera(render_hand or hand, camera).render(Pose(angles, WRIST))
    return FrontEnd(hand, camera).extract(Frame(r.image, 0, 0)), r


@pytest.mark.parametrize("name", ["default_right", "default_left"])
def test_batched_long_finger_joints_equal_finger_points(name):
    from glovedrv.profile.io import load_hand_profile

    model = OutlineModel(load_hand_profile(name))
    a = np.random.default_rng(1).uniform([0, -20, 0, 0], [90, 20, 100, 80], (4, 7, 4))
    ref = np.stack([finger_points(model.geom, r, a[r - 1]) for r in range(1, 5)])
    np.testing.assert_allclose(long_finger_points(model.geom, [1, 2, 3, 4], a), ref, atol=1e-9)


@pytest.mark.parametrize("pose", [(5.0, 5.0, 3.0), (45.0, 50.0, 30.0), (80.0, 100.0, 60.0)])
def test_measured_reach_matches_the_model_and_falls_as_the_fingers_curl(hand, camera, pose):
    angles = _pose(*pose)
    f, _ = _features(hand, camera, angles)
    pred = OutlineModel(hand).hand_reach(angles, f.marker.rotation, f.marker.position_mm).max(axis=0)
    assert np.isnan(f.finger_reach_mm[0])
    np.testing.assert_allclose(f.finger_reach_mm[1:], pred[1:], atol=4.0)
    if pose[0] < 10:  # open: about each finger's length
        lengths = HandGeometry.from_profile(hand).lengths[1:].sum(axis=1)
        assert np.all(f.finger_reach_mm[1:] > 0.85 * lengths)
    if pose[0] > 70:
        assert np.all(f.finger_reach_mm[1:] < 30.0)


def _context(hand, f, answers_deg, sources):
    answers = {r: FingerAnswer(np.asarray(answers_deg[r], dtype=float), sources[r], 0.5, {}) for r in range(5)}
    return EstimationContext(f, hand, HandGeometry.from_profile(hand), None, answers, (), None, {}, None)


def test_refinement_moves_a_wrong_prior_toward_the_reading(hand, camera):
    truth = _pose(40.0, 50.0, 30.0)
    f, _ = _features(hand, camera, truth)
    prior = truth.copy()
    prior[2] = [85.0, 0.0, 95.0, 60.0]  # the middle finger read as clenched
    strat = OutlineStrategy(hand, camera)
    out = strat.estimate(_context(hand, f, prior, ["ik"] * 5), [2])
    assert 2 in out and out[2].source == "ik"  # the answer keeps its strategy's source
    got = out[2].angles_deg
    assert abs(got[0] - 40.0) < 0.5 * abs(prior[2, 0] - 40.0)
    refined = prior.copy()
    refined[2] = got
    pred = OutlineModel(hand).hand_reach(refined, f.marker.rotation, f.marker.position_mm).max(axis=0)
    assert abs(pred[2] - f.finger_reach_mm[2]) < 1.5 * strat.settings.sigma_mm  # what the outline says


def test_a_larger_hand_is_calibrated_from_visible_frames(hand, camera):
    """Fingers seen and solved give the measured / modelled ratio: about 1.1 for a hand 10 % larger,
    so its curled fingers are not read as open."""
    a = hand.anthropometry
    big = scaled(hand, a.hand_length_mm * 1.1, a.hand_breadth_mm * 1.1, name="big")
    strat = OutlineStrategy(hand, camera)
    open_ = _pose(10.0, 10.0, 6.0)
    for _ in range(4):
        f, _ = _features(hand, camera, open_, render_hand=big)
        strat.estimate(_context(hand, f, open_, ["ik"] * 5), [])
    ratios = [strat.ratio(r) for r in range(1, 5)]
    assert all(1.04 < k < 1.18 for k in ratios), ratios
    fist = _pose(75.0, 95.0, 60.0)
    f, _ = _features(hand, camera, fist, render_hand=big)
    prior = fist.copy()
    prior[1:, 0] = 60.0  # the stale group read less flexion
    out = strat.estimate(_context(hand, f, prior, ["ik"] + ["table"] * 4), [1, 2, 3, 4])
    assert out and np.mean([out[r].angles_deg[0] for r in out]) > 63.0


def test_no_marker_or_reading_means_no_answer(hand, camera):
    f, _ = _features(hand, camera, _pose(40, 50, 30))
    strat = OutlineStrategy(hand, camera)
    from dataclasses import replace

    assert strat.estimate(_context(hand, replace(f, finger_reach_mm=None), _pose(80, 90, 60), ["table"] * 5),
                          [1, 2]) == {}
    assert strat.estimate(_context(hand, replace(f, marker=None), _pose(80, 90, 60), ["table"] * 5), [1, 2]) == {}


def _refine_one(hand, camera, truth, prior_row, row=2):
    f, _ = _features(hand, camera, truth)
    prior = truth.copy()
    prior[row] = prior_row
    return OutlineStrategy(hand, camera).estimate(_context(hand, f, prior, ["ik"] * 5), [row])[row].angles_deg


def test_a_finger_curled_to_its_knuckle_leans_to_a_clenched_pip(hand, camera):
    """A reading at the knuckle says nothing of PIP past ~80 deg; the clenched component of the prior lifts an
    answer the stale group left half-clenched, and the outline keeps MP."""
    got = _refine_one(hand, camera, _pose(75.0, 100.0, 60.0), [75.0, 0.0, 80.0, 50.0])
    assert got[2] > 85.0
    assert abs(got[0] - 75.0) < 12.0


def test_a_fist_leans_to_the_clench_more_than_one_curled_finger_among_half_bent_ones(hand, camera):
    """With the hand-level clench on (``clench_from_pip_deg``, off by default): the same curled middle
    finger, answered at PIP 80, is lifted further
    toward a clench when the other long fingers are answered clenched (a fist) than when they are answered
    half bent (a ball grasp), where the prior keeps its flat share."""
    from glovedrv.temporal.outline import OutlineSettings

    on = OutlineSettings(clench_from_pip_deg=76.0, fist_hypothesis=None)  # the share alone, no hand hypotheses
    truth = _pose(75.0, 100.0, 60.0)
    f, _ = _features(hand, camera, truth)
    got = {}
    for name, others in (("fist", [75.0, 0.0, 98.0, 60.0]), ("ball", [40.0, 0.0, 45.0, 25.0])):
        answers = truth.copy()
        answers[1:] = others
        answers[2] = [75.0, 0.0, 80.0, 50.0]
        ctx = _context(hand, f, answers, ["ik"] * 5)
        got[name] = OutlineStrategy(hand, camera, on).estimate(ctx, [2])[2].angles_deg
    assert got["fist"][2] > 94.0
    assert got["fist"][2] > got["ball"][2] + 4.0
    strat = OutlineStrategy(hand, camera, on)
    share = [strat.clench_weight(p) for p in (45.0, 76.0, 92.0)]
    assert abs(share[0] - strat.settings.clench_share_min) < 0.01 and share[0] < share[1] < share[2]
    assert share[2] > 0.95


def test_the_hands_hypotheses_lift_a_curled_finger_in_a_fist_more_than_beside_half_bent_ones(hand, camera):
    """The same curled middle finger, answered at PIP 80: refined with the other hidden fingers of a fist (all read
    at their knuckles) it leans to the clench; beside hidden fingers whose readings show them half bent (a ball
    grasp) the hand's "none clenches" hypothesis wins and the clench's pull fades. Without the hypotheses
    (``fist_hypothesis=None``) both read alike."""
    from glovedrv.temporal.outline import OutlineSettings

    stale, half = [75.0, 0.0, 80.0, 50.0], [35.0, 0.0, 45.0, 25.0]
    fist = _pose(75.0, 100.0, 60.0)
    ball = fist.copy()
    ball[[1, 3, 4]] = half
    got: dict[tuple[str, bool], float] = {}
    for name, truth in (("fist", fist), ("ball", ball)):
        f, _ = _features(hand, camera, truth)
        answers = truth.copy()
        answers[2] = stale
        if name == "fist":
            answers[1:] = stale
        for hyp in (True, False):
            st = OutlineSettings() if hyp else OutlineSettings(fist_hypothesis=None)
            ctx = _context(hand, f, answers, ["ik"] + ["posture"] * 4)
            got[name, hyp] = OutlineStrategy(hand, camera, st).estimate(ctx, [1, 2, 3, 4])[2].angles_deg[2]
    assert got["fist", True] > got["ball", True] + 5.0
    assert got["fist", True] > 85.0
    assert abs(got["fist", False] - got["ball", False]) < 1.0


def test_a_calibrated_coupling_sets_the_dip_of_an_unseen_distal_segment(hand, camera):
    """With the finger's own DIP / PIP in the profile (setup's calibration), a clenched finger's DIP -- under
    the palm, no evidence -- follows it rather than the real-hand range's middle."""
    data = hand.model_dump(mode="python")
    data["coupling"]["middle"] = {"dip_from_pip": 0.3, "mp_from_pip": 0.8}
    coupled = type(hand).model_validate(data)
    truth = _pose(75.0, 100.0, 30.0)
    plain = _refine_one(hand, camera, truth, [75.0, 0.0, 100.0, 60.0])
    own = _refine_one(coupled, camera, truth, [75.0, 0.0, 100.0, 60.0])
    assert own[3] < plain[3] - 10.0
    assert abs(own[3] - 30.0) < 10.0


@pytest.mark.parametrize("name", ["default_right", "default_left"])
def test_batched_own_reach_equals_the_whole_hand_prediction(name, camera):
    """The candidates' fast path (points in each finger's flexion plane, turned by its abduction) reads what
    the whole-hand prediction reads for each finger in its own strip."""
    from glovedrv.profile.io import load_hand_profile

    model = OutlineModel(load_hand_profile(name))
    rng = np.random.default_rng(2)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, 0.98, -0.2], [0.0, 0.2, 0.98]])
    pos = np.array([5.0, -10.0, 350.0])
    hands = rng.uniform([0, -20, 0, 0], [90, 20, 100, 80], (6, 5, 4))
    own = model.own_reach([1, 2, 3, 4], hands[:, 1:].transpose(1, 0, 2), rot, pos)  # (4, 6)
    ref = np.stack([np.diag(model.hand_reach(h, rot, pos))[1:] for h in hands], axis=1)
    np.testing.assert_allclose(own, ref, atol=1e-9)


def test_a_hidden_thumbs_guess_does_not_hide_a_curled_finger(hand, camera):
    """A hidden thumb answered as lying across the ring finger's strip, farther than the outline there: the
    thumb's answer is a guess, so the ring finger's own reading still counts (with it taken as certain,
    every ring posture misses alike and the reading says nothing)."""
    from dataclasses import replace

    from glovedrv.temporal.outline import OutlineSettings

    truth = np.array([[20.0, 20.0, 10.0, 10.0], [5, 0, 5, 3], [5, 0, 5, 3], [75, 0, 95, 55], [80, 0, 95, 60]])
    f, _ = _features(hand, camera, truth)
    f = replace(f, tip_visible=np.array([False, True, True, False, False]))
    answers = truth.copy()
    answers[0] = [50.0, 40.0, 40.0, 20.0]  # the thumb's guess
    answers[3] = [40.0, 0.0, 90.0, 55.0]  # the ring finger read half open
    model = OutlineModel(hand)
    assert model.hand_reach(answers, f.marker.rotation, f.marker.position_mm)[0, 3] > f.finger_reach_mm[3] + 10
    got = {}
    for uncertain in (True, False):
        # the clenched component off: the likelihood alone, which the thumb hypothesis changes
        off = OutlineSettings(uncertain_thumb=uncertain, clench_share_min=0.0, clench_share=0.0)
        strat = OutlineStrategy(hand, camera, off)
        ctx = _context(hand, f, answers, ["table", "ik", "ik", "table", "table"])
        got[uncertain] = strat.estimate(ctx, [3])[3].angles_deg[0]
    assert abs(got[True] - 75.0) < 6.0
    assert abs(got[True] - 75.0) < abs(got[False] - 75.0) - 3.0


def test_the_clench_share_is_flat_by_default(hand, camera):
    strat = OutlineStrategy(hand, camera)
    assert strat.clench_weight(45.0) == strat.clench_weight(95.0) == strat.settings.clench_share_min == 0.45


@pytest.mark.parametrize("p", [0.0, 1.0, -0.5, 1.5])
def test_a_hand_hypothesis_prior_outside_zero_to_one_is_refused_when_set(p):
    with pytest.raises(ValueError, match="fist_hypothesis"):
        OutlineSettings(fist_hypothesis=p)
    assert OutlineSettings(fist_hypothesis=None).fist_hypothesis is None
