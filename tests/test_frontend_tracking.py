"""Front-end tracking: after a frame with the marker only the hand's region of the next frame is
processed, with the same features as processing the whole frame; lost markers, jumps and a hand
leaving the image fall back to the whole frame."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("glovedrv.render", reason="the synthetic camera (glovedrv.render) is not built yet")

import cv2  # noqa: E402

from glovedrv.features.aruco import MarkerDetector  # noqa: E402
from glovedrv.features.denoise import Denoiser  # noqa: E402
from glovedrv.features.frontend import FrontEnd  # noqa: E402
from glovedrv.pose import Pose, WristPose  # noqa: E402
from glovedrv.render import RenderOptions  # noqa: E402
from glovedrv.render.camera import SyntheticCamera  # noqa: E402
from glovedrv.render.motion import load_motion  # noqa: E402
from glovedrv.types import Frame  # noqa: E402

OPTS = RenderOptions(seed=0, noise_sigma=2.0, blur_px=0.8, background="texture")


@pytest.fixture(scope="module")
def cam(hand, camera):
    return SyntheticCamera(hand, camera, OPTS)


@pytest.fixture(scope="module")
def demo_frames(hand, cam):
    motion = load_motion("demo", hand)
    return [cam.render(motion.pose_at(i / 15.0), i).image for i in range(16)]


def _pose(x_mm: float = 0.0, y_mm: float = 0.0, z_mm: float = 350.0, yaw: float = 0.0) -> Pose:
    angles = np.full((5, 4), np.nan)
    angles[1:, 0], angles[1:, 1], angles[1:, 2] = 10.0, 0.0, 15.0
    angles[0, :3] = (30.0, 20.0, 20.0)
    return Pose(angles, WristPose((x_mm, y_mm, z_mm), (0.0, 0.0, yaw)))


def _run(fe: FrontEnd, images) -> list:
    out = []
    for i, im in enumerate(images):
        out.append((fe.extract(Frame(im, i, 0)), fe.last_roi))
    return out


def _tracked_matches_whole(fe: FrontEnd, hand, camera, images, settings=None) -> list:
    """Run ``fe`` (tracking) and an untracked front end with the same ``settings`` over ``images``;
    assert every frame's features agree; return ``fe``'s (features, roi) per frame."""
    tracked = _run(fe, images)
    whole = _run(FrontEnd(hand, camera, {**(settings or {}), "track": False}), images)
    assert all(r is None for _, r in whole)
    for (a, _), (b, _) in zip(tracked, whole, strict=True):
        _same(a, b)
    return tracked


def _same(a, b) -> None:
    """Tracked and untracked features of one frame agree."""
    assert (a.marker is None) == (b.marker is None)
    if a.marker is not None:
        np.testing.assert_allclose(a.marker.corners_px, b.marker.corners_px, atol=1e-9)
        np.testing.assert_allclose(a.marker.rotation, b.marker.rotation, atol=1e-9)
    np.testing.assert_array_equal(a.tip_visible, b.tip_visible)
    np.testing.assert_allclose(a.tips_px, b.tips_px, atol=1e-9, equal_nan=True)
    assert (a.silhouette is None) == (b.silhouette is None)
    if a.silhouette is not None:
        for k in ("area_px", "hull_perimeter_px", "aspect"):
            assert getattr(a.silhouette, k) == pytest.approx(getattr(b.silhouette, k), rel=1e-9), k


def test_denoiser_roi_equals_the_whole_frame_inside_it(demo_frames):
    d = Denoiser()
    whole, part = d(demo_frames[3]), d(demo_frames[3], (40, 30, 201, 177))
    assert part.roi == (40, 30, 201, 177) and whole.roi is None
    np.testing.assert_array_equal(part.small[30:177, 40:201], whole.small[30:177, 40:201])
    np.testing.assert_array_equal(part.hsv[30:177, 40:201], whole.hsv[30:177, 40:201])
    assert not part.small[:30].any() and not part.hsv[:, 201:].any()  # nothing computed outside
    assert d(demo_frames[3], (0, 0, 320, 240)).roi is None  # an ROI covering the frame is the frame


def test_grey_is_converted_only_where_the_marker_is_searched(hand, camera, demo_frames):
    det, d = MarkerDetector(hand, camera), Denoiser()
    first = d(demo_frames[0])
    prev = det.detect(first)
    assert prev is not None and det.last_search.startswith("full") and "gray" in first.__dict__
    nxt = d(demo_frames[1])
    m = det.detect(nxt, prev)
    assert m is not None and det.last_search == "roi"
    assert "gray" not in nxt.__dict__  # the whole frame's grey was never needed
    ref = det.detect(cv2.cvtColor(demo_frames[1], cv2.COLOR_BGR2GRAY), prev)  # the ndarray API: same answer
    np.testing.assert_allclose(m.corners_px, ref.corners_px, atol=1e-9)


@pytest.mark.parametrize("settings", [{}, {"denoise.scale": 1}, {"denoise.scale": 4},
                                      {"denoise.median_ksize": 3}, {"segmentation.keep": "largest"}])
def test_tracking_gives_the_untracked_features_on_a_motion(hand, camera, demo_frames, settings):
    tracked = _tracked_matches_whole(FrontEnd(hand, camera, settings), hand, camera, demo_frames, settings)
    assert tracked[0][1] is None  # the first frame searches everything
    rois = [r for _, r in tracked[1:]]
    assert all(r is not None for r in rois), "tracking never engaged"
    h, w = tracked[0][0].mask.shape
    assert all((r[2] - r[0]) * (r[3] - r[1]) < 0.5 * w * h for r in rois)  # and it is a real saving


def test_a_lost_marker_and_reset_search_the_whole_frame(hand, camera, cam):
    fe = FrontEnd(hand, camera)
    no_marker = SyntheticCamera(hand, camera, RenderOptions(seed=0, noise_sigma=2.0, aruco=False))
    ims = [cam.render(_pose(), 0).image, cam.render(_pose(2.0), 1).image, no_marker.render(_pose(4.0), 2).image,
           cam.render(_pose(6.0), 3).image, cam.render(_pose(8.0), 4).image]
    got = _run(fe, ims)
    assert [r is None for _, r in got] == [True, False, True, True, False]
    assert got[2][0].marker is None and got[3][0].marker is not None
    fe.reset()
    assert fe.extract(Frame(ims[4], 5, 0)).marker is not None and fe.last_roi is None


def test_a_jump_and_a_hand_leaving_the_image_match_untracked(hand, camera, cam):
    # a jump of 60 mm (the hand box leaves the ROI), then the hand sliding out over the right edge
    poses = [_pose(), _pose(1.0), _pose(60.0), _pose(62.0), _pose(100.0), _pose(130.0), _pose(150.0),
             _pose(160.0), _pose(160.0, yaw=8.0)]
    ims = [cam.render(p, i).image for i, p in enumerate(poses)]
    tr = FrontEnd(hand, camera)
    tracked = _tracked_matches_whole(tr, hand, camera, ims)
    assert tracked[2][1] is None or tr.roi_fallbacks >= 1  # the jump was redone on the whole frame
    edge = [f for f, _ in tracked[4:] if f.mask is not None and f.mask[:, -1].any()]
    assert edge, "the hand never reached the image edge: the test poses are wrong"
    assert any(r is not None for f, r in tracked[4:] if f.mask is not None and f.mask[:, -1].any()), \
        "a hand cut by the image edge should still be tracked"


def test_one_lm_refinement_per_tracked_frame(hand, camera, demo_frames, monkeypatch):
    det, d = MarkerDetector(hand, camera), Denoiser()
    prev = det.detect(d(demo_frames[0]))
    calls = []
    real = cv2.solvePnPRefineLM

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(cv2, "solvePnPRefineLM", counting)
    for im in demo_frames[1:]:
        prev = det.detect(d(im), prev)
        assert prev is not None
    assert len(calls) <= len(demo_frames[1:]) + 2  # one per frame (a second only when the first could be worse)


def test_the_roi_leads_a_fast_hand_so_it_is_not_redone_whole(hand, camera, cam):
    """A hand sweeping at 0.6 m/s: the ROI, led by the box's last step, keeps it (no whole-frame redo
    once there is a step) with the default margin, where a ROI that only grew the last box loses it on
    nearly every frame; the same features either way."""
    poses = [_pose(-90.0 + 20.0 * i) for i in range(9)]  # 20 mm a frame at 30 fps, 350 mm away
    ims = [cam.render(p, i).image for i, p in enumerate(poses)]
    led = FrontEnd(hand, camera)
    tracked = _tracked_matches_whole(led, hand, camera, ims)
    assert led.roi_fallbacks <= 1  # frame 1: no step to lead by yet
    assert all(r is not None for _, r in tracked[2:])
    x0 = [r[0] for _, r in tracked[2:]]
    assert all(b > a for a, b in zip(x0, x0[1:], strict=False))  # the ROI moves with the hand
    unled = FrontEnd(hand, camera)

    def forget(shape, fe=unled, orig=unled._track_roi):
        fe._prev_box = None
        return orig(shape)

    unled._track_roi = forget
    _run(unled, ims)
    assert unled.roi_fallbacks >= 5  # without the lead this margin is too small for this speed
