"""Online hand-size adaptation (glovedrv.temporal.size_adapt) and the limit-dwelling posture prior."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.features.silhouette import silhouette_features
from glovedrv.kinematics import HandGeometry
from glovedrv.limits import JointLimits
from glovedrv.pose import WristPose
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.profile.scale import scaled
from glovedrv.render import RenderOptions, SyntheticCamera
from glovedrv.synergy import grasp_pose
from glovedrv.temporal.combiner import BEST_POLICY, THESIS_POLICY, TemporalCombiner
from glovedrv.temporal.posture import LIMIT_SHARES, grasp_library
from glovedrv.temporal.size_adapt import RENDER_SIZE, SilhouetteScale
from glovedrv.types import Features, MarkerPose

PROF = load_hand_profile("default_right")
CAM = load_camera_profile("webcam_640x480")
GEOM = HandGeometry.from_profile(PROF)
CENTRE = np.asarray(PROF.markers.aruco.center_mm, dtype=float)


def frame_of(hand, angles, wrist, visible=(True,) * 5, seq=0):
    """Features of ``hand`` rendered at ``angles`` (silhouette only, as the front end measures it)."""
    sc = SyntheticCamera(hand, CAM, RenderOptions(markers=True))
    lens = sc.lens_for(RENDER_SIZE)
    mask = sc.render_silhouette(angles, wrist, RENDER_SIZE)
    sil = silhouette_features(mask, wrist.rotation_matrix(), wrist.position_mm, CENTRE, lens.fx, lens.fy, lens.cx,
                              lens.cy)
    marker = MarkerPose(wrist.rotation_matrix(), np.array(wrist.position_mm), np.zeros((4, 2)))
    return Features(seq, seq * 33_000_000, (640, 480), marker, np.zeros((5, 2)), np.asarray(visible), sil)


def ik_answers(angles, source="ik"):
    return {r: FingerAnswer(np.asarray(angles[r], float), source, 0.9) for r in range(5)}


def ctx_of(feat, answers):
    return EstimationContext(feat, PROF, GEOM, CAM, answers, (), None)


OPEN = np.asarray(grasp_pose(PROF, 5.0, 10.0), dtype=float).reshape(5, 4)
WRIST = WristPose((0.0, -40.0, 360.0), (5.0, -5.0, 3.0))


def test_learns_a_bigger_hand_and_corrects_its_silhouette():
    a = PROF.anthropometry
    big = scaled(PROF, a.hand_length_mm * 1.08, a.hand_breadth_mm * 1.04, name="big")
    s = SilhouetteScale(PROF, CAM)
    feat = frame_of(big, OPEN, WRIST)
    for _ in range(s.min_samples - 1):
        s.observe(ctx_of(feat, ik_answers(OPEN)))
    assert s.log_ratio() is None and s.correct(feat) is feat  # too few samples: nothing changes
    s.observe(ctx_of(feat, ik_answers(OPEN)))
    la, lp, _ = s.log_ratio()
    assert 0.05 < la < 0.25 and 0.02 < lp < 0.15  # ~ (1.08 * 1.04) area, ~1.06 perimeter
    # a fist of the big hand, corrected, measures like the profile's own fist
    fist = np.asarray(grasp_pose(PROF, 95.0, 50.0), dtype=float).reshape(5, 4)
    own = frame_of(PROF, fist, WRIST).silhouette.area_mm2
    raw = frame_of(big, fist, WRIST)
    fixed = s.correct(raw).silhouette.area_mm2
    assert abs(fixed / own - 1) < abs(raw.silhouette.area_mm2 / own - 1)
    s.reset()
    assert s.samples == 0


def test_only_all_visible_ik_frames_are_samples():
    s = SilhouetteScale(PROF, CAM)
    hidden = frame_of(PROF, OPEN, WRIST, visible=(True, True, False, True, True))
    feat = frame_of(PROF, OPEN, WRIST)
    for _ in range(5):
        s.observe(ctx_of(hidden, ik_answers(OPEN)))
        s.observe(ctx_of(feat, ik_answers(OPEN, source="table")))
        s.observe(ctx_of(feat, {r: v for r, v in ik_answers(OPEN).items() if r != 3}))
    assert s.samples == 0
    for _ in range(5):
        s.observe(ctx_of(feat, ik_answers(OPEN)))
    la, lp, lx = s.log_ratio()
    assert max(abs(la), abs(lp), abs(lx)) < 0.03  # the profile's own hand: ratio ~1


def test_its_camera_is_made_at_the_first_sample_not_with_the_pipeline():
    s = SilhouetteScale(PROF, CAM)  # built by the combiner on the stream's first frame, before its estimate is out
    feat = frame_of(PROF, OPEN, WRIST)
    assert s.correct(feat) is feat and "_cam" not in vars(s)
    s.observe(ctx_of(feat, ik_answers(OPEN)))  # after the frame's output (the combiner's after_frame)
    assert s.samples == 1 and "_cam" in vars(s)


class Echo:
    """A strategy recording the area it was given."""

    name = "table"

    def __init__(self):
        self.areas = []

    def estimate(self, ctx, fingers):
        self.areas.append(ctx.features.silhouette.area_mm2)
        return {r: FingerAnswer(np.zeros(4), self.name, 0.5) for r in fingers}

    def reset(self):
        pass


class IK:
    name = "ik"

    def estimate(self, ctx, fingers):
        return {r: FingerAnswer(OPEN[r], "ik", 0.9) for r in fingers if ctx.features.tip_visible[r]}

    def reset(self):
        pass


def test_best_policy_corrects_the_stale_fingers_features_and_thesis_does_not():
    a = PROF.anthropometry
    big = scaled(PROF, a.hand_length_mm * 1.08, a.hand_breadth_mm * 1.04, name="big")
    seen = frame_of(big, OPEN, WRIST)
    hid = frame_of(big, OPEN, WRIST, visible=(True, False, False, False, False))
    for policy, corrected in ((BEST_POLICY, True), (THESIS_POLICY, False)):
        echo = Echo()
        comb = TemporalCombiner(policy)
        for i in range(5):
            comb.combine(ctx_of(replace(seen, seq=i, timestamp_ns=i * 33_000_000), {}), {"ik": IK(), "table": echo})
        late = replace(hid, seq=90, timestamp_ns=3_000_000_000)  # stale: the tables answer
        comb.combine(ctx_of(late, {}), {"ik": IK(), "table": echo})
        assert echo.areas, policy
        ratio = echo.areas[-1] / hid.silhouette.area_mm2
        assert (ratio < 0.95) if corrected else (ratio == 1.0)
        assert (comb.scale is not None) == corrected


def test_library_can_dwell_at_the_limits():
    hi = JointLimits.from_profile(PROF).hi

    def shares(a):
        clenched = np.all(a[:, 1:, 2] >= hi[1:, 2] - 12, axis=1) & np.all(a[:, 1:, 0] >= hi[1:, 0] - 12, axis=1)
        flat = np.all(a[:, 1:, 2] <= 12, axis=1) & np.all(a[:, 1:, 0] <= 12, axis=1)
        return clenched.mean(), flat.mean()

    base = grasp_library(PROF, 20_000, seed=2)
    assert np.array_equal(base, grasp_library(PROF, 20_000, seed=2, limit_shares=(0.0, 0.0)))  # default unchanged
    fist, flat = shares(grasp_library(PROF, 20_000, seed=2, limit_shares=LIMIT_SHARES))
    fist0, flat0 = shares(base)
    assert fist >= 0.9 * LIMIT_SHARES[0] and fist > fist0 + 0.8 * LIMIT_SHARES[0]
    assert flat >= 0.9 * LIMIT_SHARES[1] and flat > flat0 + 0.8 * LIMIT_SHARES[1]


def test_a_failing_size_adaptation_leaves_the_features_as_measured():
    class Broken:
        def observe(self, ctx, answers):
            raise RuntimeError("render failed")

    comb = TemporalCombiner(BEST_POLICY)
    comb.scale = Broken()
    echo = Echo()
    hid = frame_of(PROF, OPEN, WRIST, visible=(True, False, False, False, False))
    for i in range(2):
        comb.combine(ctx_of(replace(hid, seq=i, timestamp_ns=i * 33_000_000), {}), {"ik": IK(), "table": echo})
    assert echo.areas == [hid.silhouette.area_mm2] * 2


def test_an_all_answered_frames_size_sample_waits_for_after_frame_with_the_same_result():
    """The sample (a render) of a frame whose five fingers were all answered is taken between frames;
    the next frame sees the same learnt scale whether after_frame ran or the next combine caught up."""
    a = PROF.anthropometry
    big = scaled(PROF, a.hand_length_mm * 1.08, a.hand_breadth_mm * 1.04, name="big")
    seen = frame_of(big, OPEN, WRIST)
    hid = frame_of(big, OPEN, WRIST, visible=(True, False, False, False, False))
    areas, counts = [], []
    for call_after in (True, False):
        echo, comb = Echo(), TemporalCombiner(BEST_POLICY)
        n = []  # samples learnt from frames 0..i, read once frame i is over (after_frame / the next combine)
        for i in range(7):
            comb.combine(ctx_of(replace(seen, seq=i, timestamp_ns=i * 33_000_000), {}), {"ik": IK(), "table": echo})
            assert comb._pending_observe is not None  # every finger answered: the render waits
            if call_after:
                comb.after_frame()
                assert comb._pending_observe is None
                n.append(comb.scale.samples)
            elif i:
                n.append(comb.scale.samples)  # frame i-1's sample, taken at the start of frame i
        comb.combine(ctx_of(replace(hid, seq=90, timestamp_ns=3_000_000_000), {}), {"ik": IK(), "table": echo})
        if not call_after:
            n.append(comb.scale.samples)
        areas.append(echo.areas[-1])
        counts.append(n)
    assert counts[0] == counts[1] and counts[0][-1] >= 3
    assert areas[0] == areas[1] and areas[0] < 0.95 * hid.silhouette.area_mm2
    comb.combine(ctx_of(replace(seen, seq=91, timestamp_ns=3_033_000_000), {}), {"ik": IK(), "table": echo})
    before = comb.scale.samples
    comb.reset()
    assert comb._pending_observe is None and comb.scale.samples == 0 < before  # a reset drops a pending sample
