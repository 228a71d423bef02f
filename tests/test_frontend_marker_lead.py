"""The marker is looked for first in a tight box moved on by its last step, then in the wide ROI, then
everywhere: the same corners whichever search finds it."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("glovedrv.render", reason="the synthetic camera (glovedrv.render) is not built yet")

from glovedrv.features.aruco import MarkerDetector, MarkerSettings  # noqa: E402
from glovedrv.features.denoise import Denoiser  # noqa: E402
from glovedrv.pose import Pose, WristPose  # noqa: E402
from glovedrv.render import RenderOptions  # noqa: E402
from glovedrv.render.camera import SyntheticCamera  # noqa: E402


def _frames(hand, camera, xs_mm):
    cam = SyntheticCamera(hand, camera, RenderOptions(seed=0, noise_sigma=2.0, blur_px=0.8, background="texture"))
    angles = np.full((5, 4), np.nan)
    angles[1:, :3] = (10.0, 0.0, 15.0)
    angles[0, :3] = (30.0, 20.0, 20.0)
    return [cam.render(Pose(angles, WristPose((x, 5.0, 360.0), (0.0, 0.0, 0.0))), i).image for i, x in enumerate(xs_mm)]


def _track(det, images):
    d, prev, out = Denoiser(), None, []
    for im in images:
        prev = det.detect(d(im), prev)
        out.append((prev, det.last_search))
    return out


def test_a_moving_marker_is_found_in_the_lead_box_with_the_wide_roi_corners(hand, camera):
    images = _frames(hand, camera, [-40.0 + 9.0 * i for i in range(8)])  # ~14 px a frame to the right
    lead = _track(MarkerDetector(hand, camera), images)
    wide = _track(MarkerDetector(hand, camera, MarkerSettings(lead_margin=0.0)), images)
    assert [s for _, s in lead] == ["full", "roi"] + ["lead"] * 6  # a step is known from the third frame on
    assert [s for _, s in wide] == ["full"] + ["roi"] * 7
    for (a, _), (b, _) in zip(lead, wide, strict=True):
        np.testing.assert_array_equal(a.corners_px, b.corners_px)


def test_a_jump_out_of_the_lead_box_falls_back_to_the_wide_roi(hand, camera):
    xs = [-40.0, -30.0, -20.0, -33.0]  # the hand turns back: out of the box ahead, still inside the wide ROI
    got = _track(MarkerDetector(hand, camera), _frames(hand, camera, xs))
    assert [s for _, s in got] == ["full", "roi", "lead", "roi"]
    assert all(m is not None for m, _ in got)
