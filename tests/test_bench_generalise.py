"""glovedrv.bench.generalise draws what it promises: individual hands, off-synergy postures, tips out of view."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.bench import generalise as g
from glovedrv.pose import Pose, WristPose
from glovedrv.render.camera import SyntheticCamera
from glovedrv.render.motion import motion_from_dict


def _lengths(prof):
    return np.array([v for f in ("index", "middle", "ring", "little")
                     for v in getattr(prof.fingers, f).lengths_mm.model_dump().values()])


@pytest.mark.parametrize("pose", g.POSES)
def test_held_postures_cover_the_real_hand_ranges(pose):
    for seed in range(20):
        a = g.held_pose(pose, np.random.default_rng(seed))
        long = [a[f] for f in ("index", "middle", "ring", "little")]
        if pose == "fist":
            assert all(95 <= f["pip"] <= 100 and 60 <= f["mp_flex"] <= 90 and 40 <= f["dip"] <= 75 for f in long)
        curled = long if pose == "ball" else long[2:]
        for f in curled:
            assert 0.2 - 1e-9 <= f["dip"] / f["pip"] <= 1.0 + 1e-9 or f["dip"] == 80.0
        if pose == "scissors":
            assert all(f["pip"] <= 15 for f in long[:2]) and all(f["pip"] >= 80 for f in long[2:])


def test_hands_differ_in_size_and_proportions(hand):
    base = _lengths(hand)
    ratios = np.array([_lengths(g.seed_hand(hand, "individual", s)) / base for s in range(101, 131)])
    per_hand = ratios / np.median(ratios, axis=1, keepdims=True)  # proportions, size taken out
    assert per_hand.std() > 0.045  # sd 6 % per segment (clipped at +-20 %)
    size = np.median(ratios, axis=1)
    assert size.min() < 0.95 and size.max() > 1.05 and np.all(np.abs(size - 1) < 0.2)
    for s in (201, 202):
        k = _lengths(g.seed_hand(hand, "off10", s)) / base
        np.testing.assert_allclose(k, 1.1 if s % 2 else 0.9, rtol=0.02)
    assert _lengths(g.seed_hand(hand, "matched", 201)).tolist() == base.tolist()


def test_appearance_is_drawn_per_seed():
    a, b = g.seed_options(201), g.seed_options(202)
    assert a != b and a.jpeg_quality > 0 and a.light_deg is not None and a.background == "texture"


def test_tips_out_framing_puts_open_fingertips_outside_the_image(hand, camera):
    out = 0
    for seed in (201, 202, 203, 204):
        w = g.seed_wrist("tips_out", seed)
        pose = Pose(np.array([[10, 15, 5, 5]] + [[3, 0, 3, 2]] * 4, dtype=float),
                    WristPose(tuple(w["position_mm"]), tuple(w["rotation_deg"])))
        r = SyntheticCamera(g.seed_hand(hand, "tips_out", seed), camera).render(pose)
        out += int((r.tips_px[1:, 1] < 0).any())
    assert out >= 3


def test_a_motion_is_open_then_held(hand):
    rng = np.random.default_rng(0)
    held = g.held_pose("fist", rng)
    spec = {"name": "x", "fps": g.FPS, "keyframes": [{"t": 0.0, "angles_deg": g.open_pose(rng)},
                                                     {"t": 1.0, "angles_deg": held}, {"t": 2.0, "angles_deg": held}]}
    m = motion_from_dict(spec, hand=hand)
    assert m.pose_at(0.0).angles_deg[1, 2] < 12
    assert abs(m.pose_at(g.HOLD_FROM_S).angles_deg[1, 2] - held["index"]["pip"]) < 1e-6


def test_score_reads_the_hidden_error_per_joint():
    """``--joints``: each flexion joint's own error, long fingers apart from the thumb, hidden fingers only."""
    from types import SimpleNamespace

    from glovedrv.types import Features

    n = 60
    vis = np.array([False, True, True, False, True])  # thumb and ring hidden
    feats = [Features(i, int(i / g.FPS * 1e9), (640, 480), None, np.full((5, 2), np.nan), vis, None)
             for i in range(n)]
    off = np.zeros((5, 4))
    off[1:] = [1.0, 50.0, 2.0, 3.0]  # abduction is no flexion joint: not scored
    off[0] = [4.0, 50.0, 5.0, 6.0]  # nor the thumb's CM radial
    off[2] = [30.0, 0.0, 30.0, 30.0]  # a visible finger's error is not a hidden one's

    class Pipe:
        extractor = SimpleNamespace(features=[])

        def reset(self):
            pass

        def process(self, frame):
            return SimpleNamespace(angles_deg=off, hand_present=True, fingers={})

    seq = g.RenderedMotion(feats, np.zeros((n, 5, 4)), np.arange(n) / g.FPS)
    s = g.score(Pipe(), seq)
    np.testing.assert_allclose(s.hidden_joints_deg, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert s.hidden_deg == pytest.approx((2.0 + 5.0) / 2)


def test_no_online_size_builds_the_pipeline_without_it(hand, camera):
    from glovedrv.bench.generalise import build

    assert build("best", hand, camera).size is not None
    assert build("best", hand, camera, online_size=False).size is None
