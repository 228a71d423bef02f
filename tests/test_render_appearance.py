"""Appearance options of the synthetic camera: light direction, motion blur, JPEG (defaults unchanged)."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.pose import Pose, WristPose
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.render.camera import SyntheticCamera
from glovedrv.render.noise import motion_blur
from glovedrv.render.options import RenderOptions
from glovedrv.render.skin import LIGHT_2D, light_direction


@pytest.fixture(scope="module")
def profiles():
    return load_hand_profile("default_right"), load_camera_profile("webcam_640x480")


def _pose() -> Pose:
    return Pose(np.full((5, 4), np.nan), WristPose((0.0, 0.0, 350.0), (0.0, 0.0, 0.0)), "right")


def test_light_direction_default_and_angle():
    assert light_direction(None) is LIGHT_2D
    np.testing.assert_allclose(light_direction(0.0), [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(light_direction(90.0), [0.0, -1.0], atol=1e-12)  # up in the image (y down)


def test_motion_blur_streaks_along_its_direction():
    img = np.zeros((41, 41, 3), np.uint8)
    img[20, 20] = 255
    out = motion_blur(img, 9.0, 0.0)  # horizontal
    row, col = out[20, :, 0].astype(int), out[:, 20, 0].astype(int)
    assert np.count_nonzero(row) >= 7 and np.count_nonzero(col) <= 3
    assert abs(int(out[..., 0].astype(int).sum()) - 255) < 20  # the kernel keeps the energy


def test_options_change_the_image_but_not_the_mask(profiles):
    hand, cam = profiles
    base = SyntheticCamera(hand, cam).render(_pose())
    for opts in (RenderOptions(light_deg=300.0), RenderOptions(motion_blur_px=5.0, motion_blur_deg=30.0),
                 RenderOptions(jpeg_quality=40)):
        r = SyntheticCamera(hand, cam, opts).render(_pose())
        assert np.array_equal(r.mask, base.mask)
        assert np.abs(r.image.astype(int) - base.image.astype(int)).mean() > 0.05, opts


def test_defaults_render_as_before(profiles):
    hand, cam = profiles
    a = SyntheticCamera(hand, cam).render(_pose()).image
    same = RenderOptions(light_deg=None, motion_blur_px=0.0, jpeg_quality=0)
    b = SyntheticCamera(hand, cam, same).render(_pose()).image
    assert np.array_equal(a, b)


@pytest.mark.parametrize("bad", [{"jpeg_quality": 101}, {"jpeg_quality": -1}, {"motion_blur_px": -1.0},
                                 {"light_deg": float("nan")}, {"motion_blur_deg": float("inf")}])
def test_bad_options_are_rejected(bad):
    with pytest.raises(ValueError):
        RenderOptions(**bad)
