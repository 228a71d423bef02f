"""Setup step 2: marker colours learned from rendered frames classify unseen rendered markers (>= 99 %)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from glovedrv.features.aruco import camera_matrix
from glovedrv.joints import FINGERS
from glovedrv.pose import Pose, WristPose
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.profile.models import HsvRange
from glovedrv.render import RenderOptions, SyntheticCamera
from glovedrv.setup.colors import (
    PixelScore,
    apply_colors,
    in_range,
    learn_colors,
    learn_range,
    overlaps,
    ranges_overlap,
    skin_conflicts,
)
from glovedrv.setup.wizard import detect_markers, synthetic_setup_frames

K3 = np.ones((3, 3), np.uint8)


@pytest.fixture(scope="module")
def world():
    hand = load_hand_profile("default_right")
    cam = load_camera_profile("webcam_640x480")
    frames = list(synthetic_setup_frames(hand, cam, 16, seed=1))
    markers = detect_markers(frames, hand, cam)
    rep = learn_colors(((f.image, m) for f, m in zip(frames, markers, strict=True)), hand, camera_matrix(cam))
    return hand, cam, rep


def _test_scenes(hand, cam, n, seed):
    """Unseen frames: other poses (some flexion, wider tilt), lighting and noise, with per-pixel marker truth.

    Truth: the same pose rendered noise-free with and without tip markers; pixels that differ are
    marker pixels (labelled by the nearest tip); the core (eroded by 1 px, the anti-aliased rim left
    out) is what must be classified as that finger's marker.
    """
    rng = np.random.default_rng(seed)
    on = SyntheticCamera(hand, cam, RenderOptions(seed=seed, background="texture"))
    off = SyntheticCamera(hand, cam, RenderOptions(seed=seed, background="texture", markers=False))
    for i in range(n):
        a = np.zeros((5, 4))
        a[1:, 1] = rng.uniform(-20, 20)
        a[1:, 2] = rng.uniform(0, 35, 4)  # mild flexion: markers seen at other angles
        a[1:, 0] = 0.8 * a[1:, 2]
        a[0, 0] = rng.uniform(0, 30)
        w = WristPose((float(rng.uniform(-30, 30)), float(rng.uniform(30, 60)), float(rng.uniform(360, 480))),
                      (float(rng.uniform(-12, 12)), float(rng.uniform(-12, 12)), float(rng.uniform(-20, 20))))
        r1 = on.render(Pose(a, w), seq=i)
        r0 = off.render(Pose(a, w), seq=i)
        diff = (cv2.absdiff(r1.image, r0.image).max(axis=2) > 20).astype(np.uint8)
        ys, xs = np.nonzero(diff)
        lab = np.full(diff.shape, -1, np.int8)
        d = np.hypot(xs[:, None] - r1.tips_px[None, :, 0], ys[:, None] - r1.tips_px[None, :, 1])
        lab[ys, xs] = np.argmin(d, axis=1)
        gain = float(rng.uniform(0.6, 1.4))
        img = cv2.convertScaleAbs(r1.image, alpha=gain)
        img = np.clip(img + rng.normal(0, rng.uniform(1, 5), img.shape), 0, 255).astype(np.uint8)
        yield img, lab, r1, cv2.cvtColor(r1.image, cv2.COLOR_BGR2HSV)


def test_learned_ranges_classify_unseen_markers_per_pixel(world):
    hand, cam, rep = world
    assert rep.complete and not rep.warnings, rep.warnings
    ranges = {f: c.hsv_range for f, c in rep.colors.items()}
    score = PixelScore(ranges)
    for img, lab, r, clean in _test_scenes(hand, cam, 12, seed=99):
        # precision is scored on the hand (skin and the other markers: what a colour range must tell
        # apart); background clutter of a marker's very colour cannot be told apart by colour, and is
        # the blob stage's job (size / shape / position checks; the per-blob test below)
        score.add(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), lab, r.mask > 0, clean)
    recall, recall_all, precision, core_n = score.recall, score.recall_all, score.precision, score.core
    assert core_n.min() > 500  # the test really saw markers
    assert recall.min() >= 0.99, dict(zip(FINGERS, recall.round(4), strict=True))
    assert recall_all.min() >= 0.97, dict(zip(FINGERS, recall_all.round(4), strict=True))
    assert precision.min() >= 0.99, dict(zip(FINGERS, precision.round(4), strict=True))


def test_learned_ranges_find_every_visible_marker_per_blob(world):
    from glovedrv.features import FrontEnd
    from glovedrv.types import Frame

    hand, cam, rep = world
    prof = apply_colors(hand, {f: c.hsv_range for f, c in rep.colors.items()})
    assert prof.markers.tips.ring.hsv_range == rep.colors["ring"].hsv_range
    fe = FrontEnd(prof, cam)
    ok = total = wrong = 0
    for img, _lab, r, _ in _test_scenes(hand, cam, 12, seed=7):
        fe.reset()
        feats = fe.extract(Frame(img, 0, 0))
        for i in range(5):
            if r.tip_visible_fraction[i] >= 0.9:
                total += 1
                err = np.hypot(*(feats.tips_px[i] - r.tips_px[i]))
                ok += bool(feats.tip_visible[i] and err < 2.0)
            elif r.tip_visible_fraction[i] == 0 and feats.tip_visible[i]:
                wrong += 1
    assert total >= 40
    assert ok / total >= 0.99 and wrong == 0, (ok, total, wrong)


def test_hue_range_wraps_around_red():
    rng = np.random.default_rng(0)
    h = np.concatenate([rng.integers(172, 180, 300), rng.integers(0, 6, 300)])
    px = np.column_stack([h, rng.integers(180, 256, 600), rng.integers(120, 256, 600)]).astype(np.uint8)
    r, centre = learn_range(px)
    assert r.low[0] > r.high[0]  # wraps
    assert centre > 170 or centre < 5
    probe = np.array([[[178, 220, 200], [2, 220, 200], [90, 220, 200], [2, 20, 200]]], np.uint8)
    assert in_range(probe, r)[0].tolist() == [True, True, False, False]


def test_overlapping_colours_are_named():
    a = HsvRange(low=[100, 100, 50], high=[120, 255, 255])
    b = HsvRange(low=[115, 80, 40], high=[130, 255, 255])
    c = HsvRange(low=[170, 100, 50], high=[5, 255, 255])
    assert ranges_overlap(a, b) and not ranges_overlap(a, c)
    assert [(x, y) for x, y, *_ in overlaps({"middle": a, "ring": b, "thumb": c})] == [("middle", "ring")]
    assert ranges_overlap(c, HsvRange(low=[2, 100, 50], high=[10, 255, 255]))  # across the wrap


def test_two_markers_of_one_colour_warn(world):
    hand, cam, _ = world
    tips = hand.markers.tips
    same = hand.model_copy(update={"markers": hand.markers.model_copy(update={"tips": tips.model_copy(
        update={"little": tips.little.model_copy(update={"color_bgr": [0, 200, 0]})})})})
    frames = list(synthetic_setup_frames(same, cam, 6, seed=3))
    rep = learn_colors(((f.image, m) for f, m in zip(frames, detect_markers(frames, same, cam), strict=True)),
                       same, camera_matrix(cam))
    assert any("of index and little are nearly the same hue" in w for w in rep.warnings), rep.warnings
    assert skin_conflicts({"x": HsvRange(low=[0, 60, 30], high=[30, 255, 255])}, hand.skin.color_bgr) == ["x"]
