"""Visibility of the fingertip markers and the silhouette mask."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from glovedrv.joints import FINGERS
from glovedrv.pose import Pose, WristPose
from glovedrv.render import RenderOptions, SyntheticCamera


@pytest.fixture(scope="module")
def cam(hand, camera):
    return SyntheticCamera(hand, camera)


def _open() -> np.ndarray:
    return np.zeros((5, 4))


def _fist() -> np.ndarray:
    a = np.zeros((5, 4))
    a[1:] = [90, 0, 100, np.nan]
    a[0] = [85, 30, 55, np.nan]
    return a


def _hue_close(bgr_pixel, bgr_ref, tol=12) -> bool:
    h = cv2.cvtColor(np.uint8([[bgr_pixel]]), cv2.COLOR_BGR2HSV)[0, 0, 0].astype(int)
    r = cv2.cvtColor(np.uint8([[bgr_ref]]), cv2.COLOR_BGR2HSV)[0, 0, 0].astype(int)
    return min(abs(h - r), 180 - abs(h - r)) <= tol


def test_open_hand_shows_every_tip(cam, hand):
    res = cam.render(Pose(_open()))
    for i, f in enumerate(FINGERS):
        assert res.truth["tip_visible_fraction"][f] > 0.95, f
        u, v = np.rint(res.tips_px[i]).astype(int)
        assert _hue_close(res.image[v, u], getattr(hand.markers.tips, f).color_bgr), f


def test_fist_hides_the_finger_tips(cam, hand):
    res = cam.render(Pose(_fist()))
    for i, f in enumerate(FINGERS[1:], start=1):
        assert res.truth["tip_visible_fraction"][f] < 0.05, f
        u, v = np.rint(res.tips_px[i]).astype(int)
        assert not _hue_close(res.image[v, u], getattr(hand.markers.tips, f).color_bgr), f


def test_one_curled_finger_is_hidden_the_others_not(cam):
    a = _open()
    a[1] = [90, 0, 100, np.nan]  # index curled under the palm
    vis = cam.render(Pose(a)).tip_visible_fraction
    assert vis[1] < 0.05
    assert (vis[[0, 2, 3, 4]] > 0.95).all()


def test_thumb_curled_behind_palm_is_hidden(cam):
    a = _open()
    a[0] = [90, 40, 60, 80]
    vis = cam.render(Pose(a)).tip_visible_fraction
    assert vis[0] < 0.1
    assert (vis[1:] > 0.95).all()


def test_a_finger_hides_the_one_behind_it(cam):
    # seen from the thumb side (roll 80 deg) the index finger stands in front of the others
    res = cam.render(Pose(_open(), WristPose((0, 0, 350), (80, 0, 0))))
    vis = res.tip_visible_fraction
    assert vis[1] > 0.9
    assert vis[2] < 0.9 and vis[3] < 0.4 and vis[4] < 0.4  # the farther along the row, the more hidden


def test_partly_outside_the_frame_counts_as_hidden(cam):
    res = cam.render(Pose(_open(), WristPose((0, -40, 350), (0, 0, 0))))  # hand shifted up, tips leave the top
    assert res.tip_visible_fraction[2] < 0.7
    assert res.tips_px[2, 1] < 10


def test_mask_covers_palm_and_matches_fast_path(cam, hand):
    for angles, wrist in ((_open(), WristPose()), (_fist(), WristPose((10, 0, 380), (15, -20, 10)))):
        res = cam.render(Pose(angles, wrist))
        pal = np.asarray(hand.palm.outline_mm)
        inner = np.column_stack([pal.mean(0) + 0.8 * (pal - pal.mean(0)), np.zeros(len(pal))])
        pts = inner @ wrist.rotation_matrix().T + wrist.position_mm
        i = cam.camera.intrinsics
        uv = np.rint(np.column_stack([i.fx * pts[:, 0] / pts[:, 2] + i.cx, i.fy * pts[:, 1] / pts[:, 2] + i.cy]))
        poly = np.zeros_like(res.mask)
        cv2.fillPoly(poly, [uv.astype(np.int32)], 255)
        assert np.all(res.mask[poly > 0] == 255)
        assert set(np.unique(res.mask).tolist()) == {0, 255}
        fast = cam.render_silhouette(angles, wrist)
        assert np.count_nonzero(fast != res.mask) == 0


def test_silhouette_batch_equals_single_and_scales(cam):
    rng = np.random.default_rng(3)
    angles = rng.uniform(0, 60, (6, 5, 4))
    angles[:, 1:, 1] = rng.uniform(-15, 15, (6, 4))
    wrists = [WristPose((0, 0, float(z)), (0, 0, 0)) for z in rng.uniform(300, 450, 6)]
    batch = cam.render_silhouettes(angles, wrists, (320, 240))
    assert batch.shape == (6, 240, 320) and batch.dtype == np.uint8
    for k in range(6):
        assert np.array_equal(batch[k], cam.render_silhouette(angles[k], wrists[k], (320, 240)))
    full = cam.render_silhouette(angles[0], wrists[0])
    small = cam.render_silhouette(angles[0], wrists[0], (160, 120))
    ratio = np.count_nonzero(full) / np.count_nonzero(small)
    assert 15.0 < ratio < 17.0  # area scales with the square of the resolution


def test_left_hand_mirrors_right(hand, left_hand, camera):
    a = _open()
    a[1:, 2] = [10, 30, 50, 70]
    a[0] = [20, 10, 10, np.nan]
    right = SyntheticCamera(hand, camera).render(Pose(a))
    left = SyntheticCamera(left_hand, camera).render(Pose(a, hand="left"))
    w = camera.width
    np.testing.assert_allclose(left.tips_px[:, 0], (w - 1) - right.tips_px[:, 0], atol=1e-6)
    np.testing.assert_allclose(left.tips_px[:, 1], right.tips_px[:, 1], atol=1e-6)
    flipped = right.mask[:, ::-1]
    inter = np.count_nonzero((flipped > 0) & (left.mask > 0))
    union = np.count_nonzero((flipped > 0) | (left.mask > 0))
    assert inter / union > 0.99
    np.testing.assert_allclose(left.tip_visible_fraction, right.tip_visible_fraction, atol=0.05)


def test_render_is_deterministic_per_seed(hand, camera):
    opts = RenderOptions(seed=5, noise_sigma=4.0, blur_px=0.8, background="texture", brightness=0.9)
    p = Pose(_open(), WristPose((5, 0, 360), (5, 10, 0)))
    a = SyntheticCamera(hand, camera, opts).render(p, seq=3).image
    b = SyntheticCamera(hand, camera, opts).render(p, seq=3).image
    assert np.array_equal(a, b)
    other_seq = SyntheticCamera(hand, camera, opts).render(p, seq=4).image
    other_seed = SyntheticCamera(hand, camera, RenderOptions(seed=6, noise_sigma=4.0, background="texture",
                                                             blur_px=0.8, brightness=0.9)).render(p, seq=3).image
    assert not np.array_equal(a, other_seq)
    assert not np.array_equal(a, other_seed)


def test_noise_and_brightness_change_statistics(hand, camera):
    p = Pose(_open())
    clean = SyntheticCamera(hand, camera).render(p).image.astype(float)
    noisy = SyntheticCamera(hand, camera, RenderOptions(noise_sigma=6.0)).render(p).image.astype(float)
    dark = SyntheticCamera(hand, camera, RenderOptions(brightness=0.5)).render(p).image.astype(float)
    assert 4.5 < np.std(noisy - clean) < 7.0
    assert abs(dark.mean() / clean.mean() - 0.5) < 0.02


def test_markers_and_aruco_can_be_switched_off(hand, camera):
    res = SyntheticCamera(hand, camera, RenderOptions(markers=False, aruco=False)).render(Pose(_open()))
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    _, ids, _ = det.detectMarkers(res.image)
    assert ids is None or len(ids) == 0
    hsv = cv2.cvtColor(res.image, cv2.COLOR_BGR2HSV)
    assert np.count_nonzero(hsv[..., 1] > 200) == 0  # no vivid marker colours left


def test_random_poses_and_views_render_consistently(cam):
    rng = np.random.default_rng(11)
    for _ in range(25):
        a = rng.uniform(-30, 130, (5, 4))
        a[rng.random((5, 4)) < 0.2] = np.nan
        rot = tuple(rng.uniform(-180, 180, 3))
        pos = (float(rng.uniform(-200, 200)), float(rng.uniform(-200, 200)), float(rng.uniform(40, 1500)))
        res = cam.render(Pose(a, WristPose(pos, rot)))
        assert np.isfinite(res.angles_deg).all()
        assert ((res.tip_visible_fraction >= 0) & (res.tip_visible_fraction <= 1)).all()
        assert np.array_equal(res.mask, cam.render_silhouette(a, WristPose(pos, rot)))


def test_palm_side_view_hides_the_aruco_marker(cam):
    res = cam.render(Pose(_open(), WristPose((0, 0, 350), (180, 0, 0))))  # the camera sees the palm
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    _, ids, _ = det.detectMarkers(res.image)
    assert ids is None or len(ids) == 0
    assert np.count_nonzero(res.mask) > 10000


@pytest.mark.parametrize("index", [[0, 0, 100, 80], [0, 0, 60, 40], [45, 0, 45, 30]])
def test_tip_hidden_behind_its_own_finger(cam, index):
    a = _open()
    a[1] = index  # the index tip bends back behind its own middle / proximal phalanx, not behind the palm
    res = cam.render(Pose(a))
    assert res.tip_visible_fraction[1] < 0.05
    assert (res.tip_visible_fraction[[0, 2, 3, 4]] > 0.95).all()


def test_concave_palm_outline_renders_and_masks_agree(hand, camera):
    outline = [list(p) for p in hand.palm.outline_mm]
    outline.insert(1, [0.0, -25.0])  # a notch in the wrist edge makes the outline concave
    concave = hand.model_copy(update={"palm": hand.palm.model_copy(update={"outline_mm": outline})})
    cam = SyntheticCamera(concave, camera)
    assert not cam.model.palm_convex
    for wrist in (WristPose(), WristPose((0, 0, 350), (20, 30, 0)), WristPose((0, 0, 350), (180, 0, 0))):
        res = cam.render(Pose(_open(), wrist))
        assert np.array_equal(res.mask, cam.render_silhouette(_open(), wrist))
    i = camera.intrinsics
    u, v = round(i.cx), round(i.cy + i.fy * 35.0 / 350.0)  # hand point (0, -35) on the back, neutral view
    assert cam.render_silhouette(_open(), WristPose())[v, u] == 0  # inside the notch
    assert SyntheticCamera(hand, camera).render_silhouette(_open(), WristPose())[v, u] == 255
