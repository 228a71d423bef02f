"""The front end on hand-drawn scenes (glovedrv.features.drawn): exact truth, no renderer."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.errors import CaptureError, UsageError
from glovedrv.features import FrontEnd, FrontEndSettings, draw_overlay, silhouette_features
from glovedrv.features.aruco import MarkerDetector, refine_corners_edges
from glovedrv.features.drawn import draw_scene
from glovedrv.geometry import rotation_to_rpy_deg
from glovedrv.interfaces import FeatureExtractor
from glovedrv.types import Frame


def frame(img: np.ndarray, seq: int = 0) -> Frame:
    return Frame(image=img, seq=seq, timestamp_ns=seq * 33_333_333, source="test")


@pytest.mark.parametrize("bg", ["plain", "clutter"])
def test_pose_tips_and_silhouette(hand, camera, bg):
    sc = draw_scene(hand, camera, rotation_deg=(12, -18, 7), position_mm=(15, 10, 370), noise_sigma=2.0,
                    background=bg, hidden=("thumb",), seed=3)
    fe = FrontEnd(hand, camera)
    assert isinstance(fe, FeatureExtractor)
    f = fe.extract(frame(sc.image))
    assert f.marker is not None
    roll, pitch, yaw = rotation_to_rpy_deg(f.marker.rotation)
    assert (roll, pitch, yaw) == pytest.approx((12, -18, 7), abs=1.0)
    assert np.linalg.norm(f.marker.position_mm - sc.position_mm) < 0.01 * 370
    assert np.abs(f.marker.corners_px - sc.corners_px).max() < 0.2
    # thumb drawn without its marker: hidden; the others found to well under a pixel
    assert f.tip_visible.tolist() == [False, True, True, True, True]
    assert np.isnan(f.tips_px[0]).all()
    err = np.hypot(*(f.tips_px[1:] - sc.tips_px[1:]).T)
    assert err.max() < 0.5
    i = camera.intrinsics
    truth = silhouette_features(sc.mask, sc.rotation, sc.position_mm, hand.markers.aruco.center_mm,
                                i.fx, i.fy, i.cx, i.cy)
    s = f.silhouette
    assert s.area_px == pytest.approx(truth.area_px, rel=0.02)
    assert s.hull_perimeter_px == pytest.approx(truth.hull_perimeter_px, rel=0.02)
    assert s.aspect == pytest.approx(truth.aspect, rel=0.02)
    assert set(f.timings_ms) == {"denoise", "marker", "tips", "silhouette", "total"}
    assert f.mask is not None and f.mask.shape == (240, 320)


def test_clutter_of_marker_colours_is_not_a_tip(hand, camera):
    # every finger hidden, background full of saturated rectangles: no tip may be reported
    sc = draw_scene(hand, camera, hidden=("thumb", "index", "middle", "ring", "little"), background="clutter",
                    seed=11, noise_sigma=1.0)
    f = FrontEnd(hand, camera).extract(frame(sc.image))
    assert not f.tip_visible.any()


def test_no_marker_means_no_pose_and_no_silhouette_figures(hand, camera):
    img = np.full((480, 640, 3), 90, np.uint8)
    f = FrontEnd(hand, camera).extract(frame(img))
    assert f.marker is None and f.silhouette is None and not f.tip_visible.any()


def test_tracking_uses_the_roi_then_falls_back(hand, camera):
    det = MarkerDetector(hand, camera)
    a = draw_scene(hand, camera, position_mm=(0, 0, 350)).image
    b = draw_scene(hand, camera, position_mm=(-90, 40, 350)).image  # jumped far: ROI misses
    p = det.detect(a[..., 1].copy())
    assert det.last_search == "full" and p is not None
    assert det.detect(a[..., 1].copy(), p) is not None and det.last_search == "roi"
    assert det.detect(b[..., 1].copy(), p) is not None and det.last_search.startswith("full")


def test_edge_refinement_beats_raw_corners(hand, camera):
    sc = draw_scene(hand, camera, rotation_deg=(20, 10, 30), position_mm=(0, 0, 400), noise_sigma=2.0)
    det = MarkerDetector(hand, camera)
    gray = sc.image[..., 1].copy()
    raw = det._search(gray, None)
    fine = refine_corners_edges(gray, raw, det.n_modules)
    assert np.abs(fine - sc.corners_px).max() < np.abs(raw - sc.corners_px).max()
    assert np.abs(fine - sc.corners_px).max() < 0.15


def test_reset_forgets_tracks(hand, camera):
    sc = draw_scene(hand, camera)
    fe = FrontEnd(hand, camera)
    fe.extract(frame(sc.image))
    assert fe._prev_marker is not None
    fe.reset()
    assert fe._prev_marker is None and np.isnan(fe._prev_tips).all()


def test_bad_frames_raise_capture_error(hand, camera):
    fe = FrontEnd(hand, camera)
    with pytest.raises(CaptureError, match="uint8"):
        fe.extract(frame(np.zeros((480, 640), np.uint8)))
    with pytest.raises(CaptureError, match="float"):
        fe.extract(frame(np.zeros((480, 640, 3), np.float32)))
    with pytest.raises(CaptureError, match="640x480"):
        fe.extract(frame(np.zeros((480, 800, 3), np.uint8)))


def test_other_resolution_of_same_aspect_scales_intrinsics(hand, camera):
    sc = draw_scene(hand, camera, position_mm=(0, 0, 350))
    import cv2

    small = cv2.resize(sc.image, (320, 240), interpolation=cv2.INTER_AREA)
    f = FrontEnd(hand, camera).extract(frame(small))
    assert f.marker is not None
    assert f.marker.position_mm[2] == pytest.approx(350, rel=0.01)


def test_settings_from_mapping():
    s = FrontEndSettings.from_mapping({"denoise.scale": 1, "segmentation": {"mode": "both"}, "keep_mask": False})
    assert s.denoise.scale == 1 and s.segmentation.mode == "both" and s.keep_mask is False
    with pytest.raises(UsageError, match="nonsense"):
        FrontEndSettings.from_mapping({"nonsense": 1})
    with pytest.raises(UsageError, match="scal"):
        FrontEndSettings.from_mapping({"denoise.scal": 1})
    with pytest.raises(UsageError, match="mode"):
        FrontEndSettings.from_mapping({"segmentation.mode": "magic"})


def test_background_subtraction_mode(hand, camera):
    empty = draw_scene(hand, camera, background="clutter", seed=5)
    # same clutter, no hand: draw with the hand far outside the picture
    bg = draw_scene(hand, camera, background="clutter", seed=5, position_mm=(5000, 0, 350)).image
    fe = FrontEnd(hand, camera, {"segmentation.mode": "background"})
    fe.learn_background(bg)
    f = fe.extract(frame(empty.image))
    i = camera.intrinsics
    truth = silhouette_features(empty.mask, empty.rotation, empty.position_mm, [0, 0, 0], i.fx, i.fy, i.cx, i.cy)
    assert f.silhouette.area_px == pytest.approx(truth.area_px, rel=0.03)
    with pytest.raises(UsageError, match="background"):
        FrontEnd(hand, camera, {"segmentation.mode": "background"}).extract(frame(empty.image))


def test_overlay_draws_without_touching_the_input(hand, camera):
    sc = draw_scene(hand, camera, noise_sigma=1.0)
    f = FrontEnd(hand, camera).extract(frame(sc.image))
    before = sc.image.copy()
    out = draw_overlay(sc.image, f, camera, hand)
    assert out.shape == sc.image.shape and out.dtype == np.uint8
    assert np.array_equal(sc.image, before)
    assert np.count_nonzero(np.any(out != sc.image, axis=2)) > 2000  # axes, hull, lines, text


def test_frontal_rotation_across_subpixel_phases(hand, camera):
    # an exactly frontal marker is the worst case for rotation (the tilt shows only through
    # perspective); on area-sampled, slightly blurred frames it must stay well under 1 degree
    import cv2

    det = MarkerDetector(hand, camera)
    errs = []
    for i, dx in enumerate(np.linspace(0.0, 1.3, 8)):
        sc = draw_scene(hand, camera, position_mm=(dx, 0.37 * dx, 350), noise_sigma=2.0, seed=i)
        gray = cv2.cvtColor(cv2.GaussianBlur(sc.image, (0, 0), 0.8), cv2.COLOR_BGR2GRAY)
        m = det.detect(gray)
        errs.append(np.degrees(np.arccos(np.clip((np.trace(m.rotation.T @ sc.rotation) - 1) / 2, -1, 1))))
    assert np.median(errs) < 0.5 and max(errs) < 1.5, errs


def test_tip_cut_by_the_image_border_keeps_its_centre(hand, camera):
    # move the hand up until the middle fingertip's marker is partly outside the top edge
    sc0 = draw_scene(hand, camera, position_mm=(0, 0, 350))
    r = float(hand.markers.tips.radius_mm * camera.intrinsics.fy / 350)
    shift_px = sc0.tips_px[2, 1] - 0.4 * r  # centre 0.4 r inside the frame: ~64 % of the disc shows
    sc = draw_scene(hand, camera, position_mm=(0, -shift_px * 350 / camera.intrinsics.fy, 350), noise_sigma=1.0)
    assert 0 < sc.tips_px[2, 1] < r
    f = FrontEnd(hand, camera).extract(frame(sc.image))
    assert f.tip_visible[2]
    assert np.hypot(*(f.tips_px[2] - sc.tips_px[2])) < 1.0
