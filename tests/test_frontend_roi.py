"""Region-of-interest processing against whole frames: the tracked front end gives the whole-frame
features bit for bit (tolerance 0) on a motion with hidden fingers and on fingertips leaving the image;
the marker found in a crop has the whole frame's corners; the optional refresh and the tips' share of
the next ROI."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("glovedrv.render", reason="the synthetic camera (glovedrv.render) is not built yet")

from glovedrv.bench import generalise as g  # noqa: E402
from glovedrv.features.aruco import MarkerDetector  # noqa: E402
from glovedrv.features.denoise import Denoiser  # noqa: E402
from glovedrv.features.frontend import FrontEnd  # noqa: E402
from glovedrv.pose import Pose, WristPose  # noqa: E402
from glovedrv.render import RenderOptions  # noqa: E402
from glovedrv.render.camera import SyntheticCamera  # noqa: E402
from glovedrv.render.motion import load_motion  # noqa: E402
from glovedrv.types import Frame  # noqa: E402

OPTS = RenderOptions(seed=3, noise_sigma=2.0, blur_px=0.8, background="texture")


@pytest.fixture(scope="module")
def hidden_frames(hand, camera):
    """Consecutive frames of the motion that hides fingertips (every 2nd frame: a faster hand)."""
    motion = load_motion("hidden_motion", hand)
    cam = SyntheticCamera(hand, camera, OPTS)
    return [cam.render(motion.pose_at(2 * i / motion.fps), i).image for i in range(24)]


@pytest.fixture(scope="module")
def tips_out_frames(hand, camera):
    """The bench's tips-out framing, the hand drifting further out of the image's top edge frame by frame."""
    w = g.seed_wrist("tips_out", 201)
    cam = SyntheticCamera(g.seed_hand(hand, "tips_out", 201), camera, OPTS)
    angles = np.array([[10, 15, 5, 5]] + [[3, 0, 3, 2]] * 4, dtype=float)
    x, y, z = w["position_mm"]
    return [cam.render(Pose(angles, WristPose((x, y - 40.0 + 5.0 * i, z), tuple(w["rotation_deg"]))), i).image
            for i in range(12)]


def _features(fe: FrontEnd, images) -> list:
    out = []
    for i, im in enumerate(images):
        out.append((fe.extract(Frame(im, i, 0)), fe.last_roi))
    return out


def _identical(a, b) -> None:
    """Tolerance 0: every feature the estimator reads, bit for bit."""
    assert (a.marker is None) == (b.marker is None)
    if a.marker is not None:
        for k in ("corners_px", "rotation", "position_mm"):
            np.testing.assert_array_equal(getattr(a.marker, k), getattr(b.marker, k), err_msg=k)
    np.testing.assert_array_equal(a.tip_visible, b.tip_visible)
    np.testing.assert_array_equal(a.tips_px, b.tips_px)  # NaN where hidden, on both sides
    assert a.silhouette == b.silhouette or (a.silhouette is not None and b.silhouette is not None and all(
        x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a.silhouette, b.silhouette, strict=True)))
    np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_array_equal(a.mask_border_px, b.mask_border_px)
    if a.finger_reach_mm is None or b.finger_reach_mm is None:
        assert a.finger_reach_mm is b.finger_reach_mm
    else:
        np.testing.assert_array_equal(a.finger_reach_mm, b.finger_reach_mm)


def _tracked_and_whole(hand, camera, images, settings=None) -> list:
    tracked = _features(FrontEnd(hand, camera, settings), images)
    whole = _features(FrontEnd(hand, camera, {**(settings or {}), "track": False}), images)
    assert all(r is None for _, r in whole)
    for (a, _), (b, _) in zip(tracked, whole, strict=True):
        _identical(a, b)
    return tracked


def test_roi_features_equal_the_whole_frame_with_hidden_fingers(hand, camera, hidden_frames):
    tracked = _tracked_and_whole(hand, camera, hidden_frames)
    rois = [r for _, r in tracked[1:]]
    assert sum(r is not None for r in rois) >= len(rois) - 2, "tracking did not engage"
    assert any(not f.tip_visible.all() for f, _ in tracked), "no hidden fingertip: the frames are wrong"


def test_roi_keeps_the_full_image_border_for_tips_out_of_the_image(hand, camera, tips_out_frames):
    tracked = _tracked_and_whole(hand, camera, tips_out_frames)
    cut = [(f, r) for f, r in tracked if len(f.mask_border_px)]
    assert cut, "the hand never reached the image border: the framing is wrong"
    assert any(r is not None for _, r in cut), "a hand cut by the image border should still be tracked"
    assert any(not f.tip_visible[1:].all() for f, _ in cut)  # long fingertips out of the image are not seen


def test_refresh_frames_give_a_whole_frame_after_n_tracked_ones(hand, camera, hidden_frames):
    tracked = _tracked_and_whole(hand, camera, hidden_frames[:12], {"track_refresh_frames": 3})
    whole = [i for i, (_, r) in enumerate(tracked) if r is None]
    assert whole == [0, 4, 8], whole


def test_a_visible_tip_off_the_hand_mask_widens_the_next_roi(hand, camera, hidden_frames):
    fe = FrontEnd(hand, camera)
    prep = Denoiser()(hidden_frames[0])
    marker = MarkerDetector(hand, camera).detect(prep)
    assert marker is not None
    quad_only = fe._box(prep, marker, (0, 0, 0, 0), prep.small_shape)
    far = np.array([[prep.full.shape[1] - 3.0, 2.0]])  # a tip near the top-right corner of the frame
    widened = fe._box(prep, marker, (0, 0, 0, 0), prep.small_shape, far)
    assert quad_only is not None and widened is not None
    assert widened[2] == prep.small_shape[1] and widened[1] == 0 and widened[0] == quad_only[0]
    # a tip detector (a plugin's) reporting a visible tip at NaN widens nothing and stops no frame
    odd = np.vstack([far, [[math.nan, 5.0]]])
    assert fe._box(prep, marker, (0, 0, 0, 0), prep.small_shape, odd) == widened


def test_the_marker_found_in_a_crop_has_the_whole_frames_corners(hand, camera, hidden_frames):
    """ArUco's perimeter limits are rates of the input image's larger side, so a crop admits smaller
    candidates than the whole frame; the marker itself is the same contour, hence the same corners.
    Crops reaching 8 to 48 px past the corners (the lead box reaches ~16 px and more, the ROI 48 px):
    found, and found with the whole frame's corners."""
    det = MarkerDetector(hand, camera)
    fast = det._detectors[0]
    for im in hidden_frames[::3]:
        gray = Denoiser()(im).gray
        whole = det._find(fast, gray)
        assert whole is not None
        (lx, ly), (hx, hy) = whole.min(axis=0), whole.max(axis=0)
        for pad in (8, 16, 24, 32, 48):
            x0, y0 = max(0, int(lx) - pad), max(0, int(ly) - pad)
            x1, y1 = min(gray.shape[1], int(hx) + pad + 1), min(gray.shape[0], int(hy) + pad + 1)
            crop = det._find(fast, np.ascontiguousarray(gray[y0:y1, x0:x1]))
            assert crop is not None, pad
            np.testing.assert_array_equal(crop + [x0, y0], whole)
