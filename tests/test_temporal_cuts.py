"""Cut detection: frames that cannot follow each other restart the temporal state (glovedrv/temporal/cuts.py)."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.errors import UsageError
from glovedrv.geometry import hand_rotation
from glovedrv.hookspecs import ComponentContext
from glovedrv.pipeline import build_pipeline
from glovedrv.plugins import collect, get_plugin_manager
from glovedrv.render import RenderOptions, SyntheticCamera
from glovedrv.render.motion import load_motion
from glovedrv.temporal.cuts import CutDetector, CutSettings
from glovedrv.types import Features, Frame, MarkerPose, SilhouetteFeatures

FPS = 30.0


def feats(i, pos=(0.0, 0.0, 350.0), rot=(0.0, 0.0, 0.0), area=9000.0, tips=None, dt=1 / FPS, marker=True):
    tips_px = np.full((5, 2), np.nan) if tips is None else np.asarray(tips, dtype=float)
    vis = np.isfinite(tips_px[:, 0])
    m = MarkerPose(hand_rotation(rot), np.asarray(pos, dtype=float), np.zeros((4, 2))) if marker else None
    sil = SilhouetteFeatures(0, 0, area, 0, 0, 400.0, 0, 0, 1.5)
    return Features(i, int(round(i * dt * 1e9)), (640, 480), m, tips_px, vis, sil)


TIP = [[np.nan, np.nan]] * 4


@pytest.mark.parametrize("jump, small, needle", [
    ({"pos": (25.0, 0.0, 350.0)}, {"pos": (4.0, 0.0, 350.0)}, "moved"),
    ({"rot": (0.0, 15.0, 0.0)}, {"rot": (0.0, 3.0, 0.0)}, "turned"),
    ({"area": 9000.0 * 1.25}, {"area": 9000.0 * 1.03}, "area"),
    ({"tips": [[100, 100]] + TIP}, {"tips": [[66, 100]] + TIP}, "fingertip"),
])
def test_each_implausible_change_is_a_cut_and_a_small_one_is_not(jump, small, needle):
    d = CutDetector()
    assert d.check(feats(0, tips=[[60, 100]] + TIP)) is None
    reason = d.check(feats(1, **jump))
    assert reason is not None and needle in reason
    d.reset()
    d.check(feats(0, tips=[[60, 100]] + TIP))
    assert d.check(feats(1, **small)) is None


def test_thresholds_are_rates_so_they_hold_at_any_frame_rate():
    d = CutDetector()
    d.check(feats(0, dt=1 / 10))
    assert d.check(feats(1, pos=(40.0, 0.0, 350.0), dt=1 / 10)) is None  # 400 mm/s at 10 fps: a motion
    d.reset()
    d.check(feats(0, dt=1 / 120))
    assert d.check(feats(1, pos=(6.0, 0.0, 350.0), dt=1 / 120)) is not None  # 720 mm/s at 120 fps: a jump


def test_gaps_backwards_time_no_marker_and_disabled():
    d = CutDetector(CutSettings(max_gap_s=0.5))
    d.check(feats(0))
    assert d.check(feats(10)) is None  # 0.33 s: within the gap
    assert "gap" in d.check(feats(40))  # 1 s
    d.reset()
    d.check(feats(5))
    assert "backwards" in d.check(feats(2))
    d.reset()
    d.check(feats(0))
    assert d.check(feats(1, marker=False)) is None  # no hand: nothing to compare; the last hand is kept
    assert d.check(feats(2, pos=(90.0, 0.0, 350.0))) is not None
    off = CutDetector(CutSettings.from_value(False))
    off.check(feats(0))
    assert off.check(feats(1, pos=(500.0, 0.0, 350.0))) is None


def test_settings_from_values_and_errors():
    assert CutSettings.from_value(None) == CutSettings() == CutSettings.from_value(True)
    assert CutSettings.from_value({"position_mm_s": 900}).position_mm_s == 900
    with pytest.raises(UsageError, match="cuts.speed"):
        CutSettings.from_value({"speed": 1})
    with pytest.raises(UsageError, match="positive"):
        CutSettings.from_value({"rotation_deg_s": -1})
    with pytest.raises(UsageError, match="mapping"):
        CutSettings.from_value("fast")


@pytest.fixture(scope="module")
def rendered(hand, camera):
    """Three frames of a motion, then a far-away unrelated pose."""
    sc = SyntheticCamera(hand, camera, RenderOptions())
    motion = load_motion("open_to_fist", hand=hand)
    out = []
    for i, t in enumerate(list(motion.frame_times())[:3]):
        out.append(Frame(sc.render(motion.pose_at(t), seq=i).image, i, int(t * 1e9), "t"))
    p = motion.pose_at(0.0)
    from dataclasses import replace

    from glovedrv.pose import WristPose
    far = replace(p, wrist=WristPose((60.0, -30.0, 300.0), (10.0, -15.0, 20.0)))
    out.append(Frame(sc.render(far, seq=3).image, 3, out[-1].timestamp_ns + int(1e9 / FPS), "t"))
    return out


def test_pipeline_restarts_the_filter_and_history_at_a_cut(hand, camera, rendered):
    registry = collect(get_plugin_manager(load_entrypoints=False))
    pipe = build_pipeline(ComponentContext(hand, camera, {}), registry)
    pipe.process(rendered[0])  # (the output stage restarts its filter when a hand appears)
    resets = []
    real = pipe.output.filter.reset
    pipe.output.filter.reset = lambda: (resets.append(1), real())[1]
    for f in rendered[1:3]:
        pipe.process(f)
    assert pipe.cut_count == 0 and len(pipe.history) > 0 and not resets
    pipe.process(rendered[3])
    assert pipe.cut_count == 1 and resets == [1]
    assert len(pipe.history) == 1  # only the frame after the cut


def test_independent_frames_match_a_fresh_pipeline(hand, camera, rendered):
    registry = collect(get_plugin_manager(load_entrypoints=False))
    ctx = ComponentContext(hand, camera, {"independent": True, "cuts": False})
    pipe = build_pipeline(ctx, registry)
    outs = [pipe.process(f) for f in rendered[:3]]
    fresh = build_pipeline(ComponentContext(hand, camera, {"cuts": False}), registry).process(rendered[2])
    assert np.allclose(outs[2].angles_deg, fresh.angles_deg)


def test_a_cut_keeps_the_learnt_hand_scale_but_forgets_the_fingers(hand, camera, rendered):
    registry = collect(get_plugin_manager(load_entrypoints=False))
    pipe = build_pipeline(ComponentContext(hand, camera, {}), registry)
    for f in rendered[:3]:
        pipe.process(f)
    comb = pipe.combiner
    assert any(t is not None for t in comb._t_seen)
    scale = comb.scale
    assert scale is not None
    pipe.forget_motion("test")
    assert all(t is None for t in comb._t_seen) and comb.scale is scale
