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
