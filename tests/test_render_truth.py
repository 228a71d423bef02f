"""Ground truth of synthetic frames agrees with an independent projection and with OpenCV's detector."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from glovedrv.geometry import hand_rotation, project, to_camera
from glovedrv.joints import FINGERS
from glovedrv.kinematics import JOINT_POINT_NAMES, HandGeometry, forward
from glovedrv.pose import Pose, WristPose
from glovedrv.render import RenderOptions, SyntheticCamera

WRISTS = [WristPose((0, 0, 350), (0, 0, 0)), WristPose((15, -10, 420), (20, -25, 30)),
          WristPose((-20, 5, 300), (-35, 15, -20))]


@pytest.fixture(scope="module")
def cam(hand, camera):
    return SyntheticCamera(hand, camera)


def _pose(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = np.zeros((5, 4))
    a[0] = rng.uniform([0, 0, 0, 0], [60, 40, 40, 50])
    a[1:, 0] = rng.uniform(0, 40, 4)
    a[1:, 1] = rng.uniform(-10, 10, 4)
    a[1:, 2] = rng.uniform(0, 50, 4)
    a[1:, 3] = np.nan
    return a


@pytest.mark.parametrize("k", range(3))
def test_tips_and_joints_match_independent_projection(cam, hand, k):
    angles, wrist = _pose(k), WRISTS[k]
    res = cam.render(Pose(angles, wrist))
    t = res.truth
    expect_angles = np.nan_to_num(angles.copy())
    expect_angles[1:, 3] = hand.synergies.dip_per_pip * angles[1:, 2]
    got = np.array([[t["angles_deg"][f][j] for j in t["angles_deg"][f]] for f in FINGERS])
    np.testing.assert_allclose(got, expect_angles, atol=1e-9)
    pts = to_camera(forward(expect_angles, HandGeometry.from_profile(hand)), hand_rotation(wrist.rotation_deg),
                    wrist.position_mm)
    i = cam.camera.intrinsics
    for fi, f in enumerate(FINGERS):
        for ji, name in enumerate(JOINT_POINT_NAMES[f]):
            np.testing.assert_allclose(t["joints_mm"][f][name], pts[fi, ji], atol=1e-9)
        tip = project(np.asarray(t["joints_mm"][f]["tip"]), i.fx, i.fy, i.cx, i.cy)
        np.testing.assert_allclose(t["tips_px"][f], tip, atol=1e-9)
        assert 0.0 <= t["tip_visible_fraction"][f] <= 1.0
    np.testing.assert_allclose(t["hand_pose"]["rotation"], hand_rotation(wrist.rotation_deg), atol=1e-12)


@pytest.mark.parametrize("k", range(3))
def test_marker_corners_match_projected_square_and_detector(cam, hand, k):
    wrist = WRISTS[k]
    res = cam.render(Pose(np.zeros((5, 4)), wrist))
    spec = hand.markers.aruco
    s = spec.side_mm / 2
    sq = np.asarray(spec.center_mm) + np.array([[-s, s, 0], [s, s, 0], [s, -s, 0], [-s, -s, 0]])
    i = cam.camera.intrinsics
    expect = project(to_camera(sq, hand_rotation(wrist.rotation_deg), wrist.position_mm), i.fx, i.fy, i.cx, i.cy)
    np.testing.assert_allclose(res.truth["marker_corners_px"], expect, atol=1e-9)
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary)),
                                  cv2.aruco.DetectorParameters())
    corners, ids, _ = det.detectMarkers(res.image)
    assert ids is not None and ids.ravel().tolist() == [spec.id]
    assert np.abs(corners[0][0] - expect).max() < 1.5  # same corner order, sub-2-pixel agreement


def test_truth_has_convention_keys(cam):
    t = cam.render(Pose(np.zeros((5, 4))), seq=7).truth
    for key in ("angles_deg", "wrist", "joints_mm", "tips_px", "tip_visible_fraction", "marker_corners_px",
                "frame", "seq", "hand_pose"):
        assert key in t
    assert t["seq"] == 7
    assert set(t["joints_mm"]["thumb"]) == {"cm", "mp", "ip", "tip"}
    assert set(t["joints_mm"]["index"]) == {"mp", "pip", "dip", "tip"}


def test_out_of_range_angles_are_clamped_in_truth(cam):
    a = np.zeros((5, 4))
    a[1, 2] = 150.0  # index PIP beyond its 100 deg limit
    a[2, 1] = -60.0  # middle abduction beyond -25
    t = cam.render(Pose(a)).truth
    assert t["angles_deg"]["index"]["pip"] == 100.0
    assert t["angles_deg"]["middle"]["mp_abd"] == -25.0


def test_scale_option_scales_image_and_pixels(hand, camera):
    full = SyntheticCamera(hand, camera).render(Pose(np.zeros((5, 4))))
    half = SyntheticCamera(hand, camera, RenderOptions(scale=0.5)).render(Pose(np.zeros((5, 4))))
    assert half.image.shape == (240, 320, 3)
    np.testing.assert_allclose((half.tips_px + 0.5) * 2 - 0.5, full.tips_px, atol=1e-9)
