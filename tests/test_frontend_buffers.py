"""Reused buffers of the tracked front end: a tracked frame writes into buffers the
next one clears only where it was written, with results equal to freshly allocated ones."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from glovedrv.features.denoise import Denoiser, RoiCanvas
from glovedrv.features.silhouette import Segmenter
from glovedrv.features.tips import TipDetector


def _image(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (96, 128, 3), dtype=np.uint8)


def test_canvas_clears_only_the_previous_roi_and_reallocates_on_a_new_shape():
    c = RoiCanvas()
    a = c.take((8, 10), (1, 1, 4, 4))
    assert not a.any()
    a[1:4, 1:4] = 7
    b = c.take((8, 10), (5, 5, 9, 8))
    assert b is a and not b.any()  # the old ROI was cleared, the same memory reused
    b[6:8, 5:9] = 3
    assert not c.take((8, 10), (2, 2, 3, 3)).any()
    d = c.take((4, 4, 3), (0, 0, 2, 2))
    assert d.shape == (4, 4, 3) and not d.any()


def test_reusing_denoiser_matches_a_fresh_one_over_moving_rois():
    fresh, reuse = Denoiser(), Denoiser(reuse_buffers=True)
    rois = [(5, 4, 40, 30), (20, 10, 60, 45), (0, 0, 30, 20), (10, 30, 64, 48), (3, 3, 9, 9)]
    for k, roi in enumerate(rois):
        img = _image(k)
        a, b = fresh(img, roi), reuse(img, roi)
        assert a.roi == b.roi == roi
        np.testing.assert_array_equal(a.small, b.small)
        np.testing.assert_array_equal(a.hsv, b.hsv)
    whole = reuse(_image(9))  # the whole frame is never a shared buffer
    assert whole.roi is None and not np.shares_memory(whole.small, b.small)


def test_raw_mask_into_a_buffer_equals_a_new_mask(hand):
    seg = Segmenter(hand.skin.color_bgr)
    prep = Denoiser()(_image(3))
    roi = (8, 6, 50, 40)
    buf = np.zeros(prep.small_shape, np.uint8)
    got = seg.raw_mask(prep.small, prep.hsv, roi=roi, out=buf)
    assert got is buf
    np.testing.assert_array_equal(got, seg.raw_mask(prep.small, prep.hsv, roi=roi))


def _disc_frame(hand, colour_row: int) -> np.ndarray:
    img = np.zeros((240, 320, 3), np.uint8)
    img[:] = hand.skin.color_bgr
    colour = getattr(hand.markers.tips, ("thumb", "index", "middle", "ring", "little")[colour_row]).color_bgr
    cv2.circle(img, (160, 120), 9, tuple(int(v) for v in colour), -1)
    return img


@pytest.mark.parametrize("row", [1, 3])
def test_tip_blobs_into_a_buffer_equal_new_blobs(hand, camera, row):
    det = TipDetector(hand, camera)
    prep = Denoiser()(_disc_frame(hand, row))
    support = np.full(prep.small_shape, 255, np.uint8)
    ref = det.detect(prep, None, None, support)
    buf = np.zeros(prep.small_shape, np.uint8)
    got = det.detect(prep, None, None, support, blobs_out=buf)
    assert got.blobs is buf and ref.blobs.any()
    np.testing.assert_array_equal(got.blobs, ref.blobs)
    np.testing.assert_array_equal(got.visible, ref.visible)
    np.testing.assert_array_equal(got.tips_px, ref.tips_px)
