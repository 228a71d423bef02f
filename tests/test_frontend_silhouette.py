"""silhouette_features: docs/method.md §7/§9 quantities on masks with known answers."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from glovedrv.features.silhouette import hull_geometry, keep_component, refine_edges, silhouette_features
from glovedrv.geometry import hand_rotation

F = 554.26
CX, CY = 319.5, 239.5
FRONTAL = hand_rotation((0, 0, 0))


def rect_mask(w: int, h: int, x0: int, y0: int, size: tuple[int, int] = (640, 480)) -> np.ndarray:
    m = np.zeros((size[1], size[0]), np.uint8)
    m[y0:y0 + h, x0:x0 + w] = 255
    return m


def test_rectangle_frontal_exact_figures():
    # 100 x 200 px rectangle centred on the principal point, hand at 400 mm, frontal
    m = rect_mask(100, 200, 270, 140)
    s = silhouette_features(m, FRONTAL, [0, 0, 400], [0, 0, 0], F, F, CX, CY)
    assert s.area_px == 100 * 200
    assert s.area_norm == pytest.approx(20000 * 400**2)
    assert s.area_mm2 == pytest.approx(20000 * 400**2 / F**2)
    # hull through pixel centres is 99 x 199 -> 596, plus pi for the half-pixel rim
    assert s.hull_perimeter_px == pytest.approx(2 * (99 + 199) + math.pi, abs=1e-6)
    assert s.perimeter_norm == pytest.approx(s.hull_perimeter_px * 400)
    assert s.perimeter_mm == pytest.approx(s.hull_perimeter_px * 400 / F)
    # the marker's x axis is horizontal in the image: h (across it) is the rectangle's height
    assert s.height_px == pytest.approx(200.0)
    assert s.width_px == pytest.approx(100.0)
    assert s.aspect == pytest.approx(2.0)


def test_yaw_turns_the_axis_lines():
    # yaw 90 deg: the marker's x axis runs vertically, so "height" is measured across the image
    m = rect_mask(100, 200, 270, 140)
    s = silhouette_features(m, hand_rotation((0, 0, 90)), [0, 0, 400], [0, 0, 0], F, F, CX, CY)
    assert s.height_px == pytest.approx(100.0, abs=1e-6)
    assert s.width_px == pytest.approx(200.0, abs=1e-6)
    assert s.aspect == pytest.approx(0.5, rel=1e-6)


def convex_mask(px: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Pixels whose centre lies inside the convex polygon ``px`` (exact, no rasteriser fatness)."""
    yy, xx = np.mgrid[0:size[1], 0:size[0]].astype(np.float64)
    inside = np.ones(xx.shape, bool)
    n = len(px)
    e0, e1 = px[1] - px[0], px[2] - px[1]
    sign = np.sign(e0[0] * e1[1] - e0[1] * e1[0])
    for i in range(n):
        a, b = px[i], px[(i + 1) % n]
        inside &= sign * ((b[0] - a[0]) * (yy - a[1]) - (b[1] - a[1]) * (xx - a[0])) >= 0
    return inside.astype(np.uint8) * 255


@pytest.mark.parametrize("pitch,roll", [(30.0, 0.0), (0.0, 40.0), (25.0, -20.0)])
def test_tilt_correction_restores_aspect(pitch, roll):
    # a flat 60 x 120 mm rectangle in the hand plane, tilted, far away through a long lens (so the
    # perspective of the farthest-point construction stays below 1 %)
    r = hand_rotation((roll, pitch, 0.0))
    t = np.array([0.0, 0.0, 3000.0])
    f, cx, cy, size = 8 * F, 639.5, 479.5, (1280, 960)
    corners = np.array([[-30, -60, 0], [30, -60, 0], [30, 60, 0], [-30, 60, 0]], float) @ r.T + t
    px = np.stack([f * corners[:, 0] / corners[:, 2] + cx, f * corners[:, 1] / corners[:, 2] + cy], axis=1)
    s = silhouette_features(convex_mask(px, size), r, t, [0, 0, 0], f, f, cx, cy)
    assert s.aspect == pytest.approx(2.0, rel=0.015)
    uncorrected = s.height_px / s.width_px  # off by cos(pitch) / cos(roll)
    c = math.cos(math.radians(pitch)) / math.cos(math.radians(roll))
    assert uncorrected == pytest.approx(2.0 * c, rel=0.015)


def test_resolution_independence_of_mm_figures():
    # the same disc-and-bar hand at 640x480 and at 160x120 (intrinsics / 4)
    def draw(k: int) -> np.ndarray:
        ss = 8
        big = np.zeros((480 // k * ss, 640 // k * ss), np.uint8)
        sc = ss / k
        cv2.ellipse(big, (int(320 * sc), int(260 * sc)), (int(70 * sc), int(110 * sc)), 15, 0, 360, 255, -1)
        cv2.line(big, (int(300 * sc), int(200 * sc)), (int(260 * sc), int(60 * sc)), 255, int(24 * sc))
        return (cv2.resize(big, (640 // k, 480 // k), interpolation=cv2.INTER_AREA) >= 128).astype(np.uint8) * 255

    r = hand_rotation((10, 15, 5))
    t = [0, 0, 380]
    full = silhouette_features(draw(1), r, t, [0, 0, 0], F, F, CX, CY)
    k = 4
    small = silhouette_features(draw(k), r, t, [0, 0, 0], F / k, F / k, (CX + 0.5) / k - 0.5, (CY + 0.5) / k - 0.5)
    assert small.area_mm2 == pytest.approx(full.area_mm2, rel=0.01)
    assert small.perimeter_mm == pytest.approx(full.perimeter_mm, rel=0.01)
    assert small.aspect == pytest.approx(full.aspect, rel=0.02)
    scaled = silhouette_features(draw(k), r, t, [0, 0, 0], F / k, F / k, (CX + 0.5) / k - 0.5, (CY + 0.5) / k - 0.5,
                                 pixel_scale=k)
    assert scaled.area_px == pytest.approx(full.area_px, rel=0.01)
    assert scaled.area_mm2 == pytest.approx(small.area_mm2)


def test_marker_centre_offset_and_distance():
    # the distance of the normalisations is the marker centre's z, not the hand origin's
    m = rect_mask(50, 50, 300, 200)
    a = silhouette_features(m, FRONTAL, [0, 0, 400], [0, 0, 0], F, F, CX, CY)
    b = silhouette_features(m, FRONTAL, [0, 0, 400], [0, 0, 20], F, F, CX, CY)  # centre 20 mm toward camera
    assert b.area_norm == pytest.approx(a.area_norm * (380 / 400) ** 2)


def test_empty_mask_and_behind_camera():
    s = silhouette_features(np.zeros((120, 160), np.uint8), FRONTAL, [0, 0, 400], [0, 0, 0], F, F, CX, CY)
    assert s.area_px == 0 and math.isnan(s.aspect)
    with pytest.raises(ValueError, match="behind"):
        silhouette_features(rect_mask(10, 10, 5, 5), FRONTAL, [0, 0, -10], [0, 0, 0], F, F, CX, CY)


def test_hull_geometry_points_are_on_the_hull():
    m = rect_mask(80, 40, 100, 100)
    n, g = hull_geometry(m, FRONTAL, [0, 0, 400], [0, 0, 0], F, F, CX, CY)
    assert n == 3200 and g is not None
    assert set(np.round(g.h_points_px[:, 1]).astype(int)) == {100, 139}
    assert set(np.round(g.w_points_px[:, 0]).astype(int)) == {100, 179}


def test_keep_component_picks_seeded_and_fills_only_small_holes():
    m = np.zeros((100, 100), np.uint8)
    m[10:60, 10:60] = 255
    m[30:32, 30:32] = 0  # noise hole (4 px)
    m[40:55, 40:55] = 0  # real hole (225 px)
    m[80:95, 80:95] = 255  # a second blob
    k = keep_component(m, (20.0, 20.0), fill_holes_px=12)
    assert k[31, 31] == 255 and k[47, 47] == 0 and k[85, 85] == 0
    k2 = keep_component(m, (85.0, 85.0), fill_holes_px=12)
    assert k2[85, 85] == 255 and k2[20, 20] == 0


def test_refine_edges_removes_threshold_bias():
    # a blurred disc on a flat background, thresholded far too generously: unmixing restores the 50 % edge
    ss = 8
    big = np.zeros((200 * ss, 200 * ss, 3), np.uint8)
    big[:] = (60, 60, 60)
    cv2.circle(big, (100 * ss, 100 * ss), 50 * ss, (120, 150, 205), -1)
    img = cv2.GaussianBlur(cv2.resize(big, (200, 200), interpolation=cv2.INTER_AREA), (0, 0), 1.0)
    truth_area = math.pi * 50 ** 2
    loose = (np.abs(img.astype(int) - [60, 60, 60]).max(axis=2) > 30).astype(np.uint8) * 255  # ~20 % mix
    assert np.count_nonzero(loose) > truth_area * 1.02
    fixed = refine_edges(img, loose)
    assert np.count_nonzero(fixed) == pytest.approx(truth_area, rel=0.01)
