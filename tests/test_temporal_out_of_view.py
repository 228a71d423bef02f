"""Fingers outside the image vs fingers hidden by the hand (glovedrv.temporal.out_of_view)."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.features.frontend import FrontEnd
from glovedrv.features.outline import border_contact
from glovedrv.hookspecs import ComponentContext
from glovedrv.joints import FINGERS
from glovedrv.pipeline import build_pipeline
from glovedrv.plugins import collect, get_plugin_manager
from glovedrv.pose import Pose, WristPose
from glovedrv.profile.io import load_hand_profile
from glovedrv.render.camera import SyntheticCamera
from glovedrv.render.options import RenderOptions
from glovedrv.synergy import grasp_pose
from glovedrv.temporal.out_of_view import SOURCE, exit_point
from glovedrv.types import Frame


def test_exit_point_is_where_the_polyline_leaves_the_image():
    poly = np.array([[100.0, 100.0], [100.0, 40.0], [100.0, -20.0]])
    np.testing.assert_allclose(exit_point(poly, 640, 480), [100.0, 0.0])
    assert exit_point(poly[:2], 640, 480) is None
    diag = np.array([[630.0, 240.0], [650.0, 260.0]])
    np.testing.assert_allclose(exit_point(diag, 640, 480), [639.0, 249.0])


def test_border_contact_lists_mask_pixels_on_the_border_in_full_resolution():
    mask = np.zeros((240, 320), np.uint8)
    assert border_contact(mask, 2.0).shape == (0, 2)
    mask[0:50, 100:110] = 255  # a finger running off the top
    pts = border_contact(mask, 2.0)
    assert len(pts) > 0 and np.all(pts[:, 1] == 0.5)
    assert 200 <= pts[:, 0].min() and pts[:, 0].max() <= 220


@pytest.fixture(scope="module")
def registry():
    return collect(get_plugin_manager(load_entrypoints=False))


def _run(hand, camera, registry, poses, policy="thesis"):
    sc = SyntheticCamera(hand, camera, RenderOptions(seed=3, noise_sigma=2.0))
    pipe = build_pipeline(ComponentContext(hand, camera, {"policy": policy, "filter": False}), registry)
    out = []
    for i, pose in enumerate(poses):
        r = sc.render(pose, seq=i)
        e = pipe.process(Frame(r.image, i, int(i * 1e9 / 30), source="test"))
        out.append((e, pipe.last_features, r))
    return out


def _open() -> np.ndarray:
    return grasp_pose(load_hand_profile("default_right"), 0.0, 10.0)


def test_raised_open_hand_keeps_its_fingers_open_and_in_hand(hand, camera, registry):
    """The open hand raised until the long fingertips leave the top: those fingers say out_of_view,
    stay open (not read as curling), no finger is ever 'none', the hand is never lost."""
    wrists = [WristPose((0.0, -10.0 - 4.0 * i, 300.0), (0.0, 0.0, 0.0)) for i in range(14)]
    res = _run(hand, camera, registry, [Pose(_open(), w) for w in wrists])
    seen_out = 0
    for e, feats, r in res:
        assert feats.marker is not None and e.hand_present
        assert all(st.source != "none" for st in e.fingers.values())
        h = r.image.shape[0]
        for j, f in enumerate(FINGERS[1:], start=1):
            gone = r.tips_px[j, 1] < 0 or r.tips_px[j, 1] > h - 1
            if gone and not feats.tip_visible[j]:
                assert e.fingers[f].source == SOURCE, (f, e.fingers[f])
                assert e.angles_deg[j, 2] < 12.0 and e.angles_deg[j, 0] < 12.0, (f, e.angles_deg[j])
                seen_out += 1
    assert seen_out >= 8
    confs = [e.fingers["middle"].confidence for e, _, _ in res if e.fingers["middle"].source == SOURCE]
    assert confs == sorted(confs, reverse=True) and confs[-1] < confs[0]  # falling while out of view


def test_fist_in_full_view_is_not_out_of_view(hand, camera, registry):
    fist = grasp_pose(hand, 100.0, 70.0)
    poses = [Pose(fist * min(1.0, i / 6), WristPose((0.0, 0.0, 350.0), (0.0, 0.0, 0.0))) for i in range(10)]
    hidden = 0
    for e, feats, _ in _run(hand, camera, registry, poses):
        hidden += int((~feats.tip_visible).sum())
        assert all(st.source != SOURCE for st in e.fingers.values())
    assert hidden >= 10  # fingers hidden by the hand, none of them taken for out of view


def test_finger_coming_back_into_the_image_leaves_out_of_view(hand, camera, registry):
    high = [WristPose((0.0, -60.0, 300.0), (0.0, 0.0, 0.0))] * 5
    back = [WristPose((0.0, -60.0 + 15.0 * i, 300.0), (0.0, 0.0, 0.0)) for i in range(1, 6)]
    res = _run(hand, camera, registry, [Pose(_open(), w) for w in high + back])
    assert res[3][0].fingers["middle"].source == SOURCE
    last, feats, _ = res[-1]
    assert feats.tip_visible[2] and last.fingers["middle"].source == "ik"


def test_frontend_reports_border_contact(hand, camera):
    sc = SyntheticCamera(hand, camera)
    fe = FrontEnd(hand, camera)
    clear = sc.render(Pose(_open(), WristPose((0.0, 40.0, 420.0), (0.0, 0.0, 0.0))))
    cut = sc.render(Pose(_open(), WristPose((0.0, -60.0, 300.0), (0.0, 0.0, 0.0))))
    f_cut = fe.extract(Frame(cut.image, 0, 0))
    fe.reset()
    f_clear = fe.extract(Frame(clear.image, 1, 0))
    assert (f_cut.mask_border_px[:, 1] < 1).sum() > 10  # fingers run off the top
    assert not (f_clear.mask_border_px[:, 1] < 1).any()


def test_contact_runs_split_at_gaps_and_per_side():
    from glovedrv.temporal.out_of_view import contact_runs

    top = np.array([[x, 0.0] for x in (*range(200, 240, 4), *range(270, 300, 4))])
    left = np.array([[0.0, y] for y in range(100, 120, 4)])
    runs = contact_runs(np.concatenate([top, left]), 640, 480, 10.0)
    spans = sorted((tuple(r[0]), tuple(r[-1])) for r in runs)
    assert spans == [((0.0, 100.0), (0.0, 116.0)), ((200.0, 0.0), (236.0, 0.0)), ((270.0, 0.0), (298.0, 0.0))]


def _raised_curl(hand, camera, registry, final_pip, frames=16):
    """The open hand raised until the long fingertips leave the top, then curling to ``final_pip`` (4,)."""
    poses = []
    for i in range(frames + 8):
        k = min(1.0, max(0.0, (i - 3) / frames))
        poses.append(Pose(grasp_pose(hand, np.asarray(final_pip, dtype=float) * k, 20.0),
                          WristPose((0.0, -60.0, 300.0), (0.0, 0.0, 0.0))))
    return [(p.angles_deg, e) for p, (e, _, _) in zip(poses, _run(hand, camera, registry, poses, "best"), strict=True)]


def test_fingers_curling_out_of_view_follow_the_fingers_that_came_back(hand, camera, registry):
    """Every long finger curls while its tip is above the image: as soon as one finger's silhouette leaves the
    border and is read curled, the ones still out of view curl with it (not held open until they re-enter)."""
    res = _raised_curl(hand, camera, registry, [100.0] * 4)
    followed = 0
    for truth, e in res:
        assert e.hand_present and all(st.source != "none" for st in e.fingers.values())
        for j, f in enumerate(FINGERS[1:], start=1):
            if e.fingers[f].source == SOURCE and truth[j, 2] > 35.0:
                assert e.angles_deg[j, 2] > 20.0, (f, truth[j], e.angles_deg[j])  # follows, not held at 0
                followed += 1
    assert followed >= 2
    for _, e in res[-4:]:  # the fist: read curled, whatever strategy answers
        assert (e.angles_deg[1:, 2] > 60.0).all(), e.angles_deg


def test_fingers_staying_out_while_the_others_curl_stay_open(hand, camera, registry):
    """Index and middle stay straight out of the top while ring and little curl: once the others have curled
    too far for a finger following them to still reach the border, the two are read open again."""
    res = _raised_curl(hand, camera, registry, [0.0, 0.0, 100.0, 100.0])
    for _, e in res[-8:]:
        for j in (1, 2):
            assert e.fingers[FINGERS[j]].source == SOURCE
            assert e.angles_deg[j, 2] < 12.0 and e.angles_deg[j, 0] < 12.0, e.angles_deg[j]
        assert (e.angles_deg[3:, 2] > 60.0).all()


def test_completed_features_grow_the_silhouette_by_what_lies_beyond_the_border():
    from glovedrv.estimation.strategy import BeyondBorder, FingerAnswer
    from glovedrv.temporal.out_of_view import completed_features
    from glovedrv.types import Features, SilhouetteFeatures

    sil = SilhouetteFeatures(100.0, 1e6, 5000.0, 40.0, 1e4, 300.0, 120.0, 100.0, 1.2)
    feats = Features(seq=0, timestamp_ns=0, image_size=(640, 480), marker=None, tips_px=np.zeros((5, 2)),
                     tip_visible=np.zeros(5, bool), silhouette=sil)
    out = BeyondBorder(length_mm=30.0, area_mm2=500.0, height_px=60.0)
    answers = {2: FingerAnswer(np.zeros(4), SOURCE, 0.5, beyond_border=out),
               3: FingerAnswer(np.zeros(4), "table", 0.5, beyond_border=out)}
    got = completed_features(feats, answers).silhouette
    assert got.area_mm2 == pytest.approx(5500.0) and got.area_px == pytest.approx(110.0)
    assert got.perimeter_mm == pytest.approx(360.0)  # one finger: both sides of its part beyond the border
    assert got.aspect > sil.aspect and got.height_px > sil.height_px
    assert completed_features(feats, {3: answers[3]}) is feats  # nothing out of view: unchanged
    diag = {2: FingerAnswer(np.zeros(4), SOURCE, 0.5, {"beyond_border_mm": 30.0})}  # extra is never decided on
    assert completed_features(feats, diag) is feats


def test_finger_out_of_view_from_the_first_frame_answers_a_relaxed_open_finger(hand, camera, registry):
    """With no previous answer a finger beyond the border is a relaxed open finger (the settings' pose), not one
    held at its lower limits."""
    from glovedrv.temporal.out_of_view import OutOfViewSettings

    relaxed = np.asarray(OutOfViewSettings().relaxed_pose_deg)
    assert relaxed[[0, 2, 3]].min() > 0.0  # the test tells it from the lower limits (0)
    (e, feats, _), = _run(hand, camera, registry, [Pose(_open(), WristPose((0.0, -60.0, 300.0), (0.0, 0.0, 0.0)))])
    out = [j for j, f in enumerate(FINGERS[1:], start=1) if e.fingers[f].source == SOURCE]
    assert len(out) >= 2
    for j in out:
        np.testing.assert_allclose(e.angles_deg[j, [0, 2, 3]], relaxed[[0, 2, 3]], atol=0.5)


def test_a_finger_held_out_holds_its_out_of_view_neighbours_out():
    from glovedrv.temporal.out_of_view import held_with_neighbours

    # index cannot follow the others (0), middle would follow half, little (no moving neighbour) fully
    assert held_with_neighbours({1: 0.0, 2: 0.5, 4: 1.0}) == {1: 0.0, 2: 0.0, 4: 1.0}
    # the hold passes along a chain of out-of-view neighbours, never raises a share
    assert held_with_neighbours({1: 0.2, 2: 1.0, 3: 0.8}) == {1: 0.2, 2: 0.2, 3: 0.2}
    assert held_with_neighbours({2: 0.7}) == {2: 0.7} and held_with_neighbours({}) == {}
