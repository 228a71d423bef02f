"""Temporal strategies on estimator contexts, and the combiner's per-finger choice of strategy."""

from __future__ import annotations

import numpy as np
from combiner_helpers import CAM, FPS, GEOM, MARKER, PROF, WRIST, Scripted

from glovedrv.estimation.strategy import EstimationContext
from glovedrv.joints import FINGERS
from glovedrv.synergy import grasp_pose
from glovedrv.temporal.combiner import BEST_POLICY, TemporalCombiner
from glovedrv.temporal.strategies import ContinuationStrategy, ShadowStrategy
from glovedrv.types import Estimate, Features, FingerState, SilhouetteFeatures


def sil(area=20000.0, perim=700.0):
    return SilhouetteFeatures(0, 0, area, 0, 0, perim, 0, 0, 1.5)


def features(seq, visible, silhouette=None, marker=MARKER):
    vis = np.asarray(visible, dtype=bool)
    tips = np.where(vis[:, None], 100.0, np.nan) * np.ones((5, 2))
    return Features(seq, int(seq / FPS * 1e9), (640, 480), marker, tips, vis, silhouette or sil())


def estimate(seq, angles, visible):
    fingers = {f: FingerState(bool(v), "ik" if v else "continuation", 0.9) for f, v in zip(FINGERS, visible,
                                                                                            strict=True)}
    return Estimate(seq, int(seq / FPS * 1e9), "right", np.asarray(angles, dtype=float), WRIST, fingers)


def ctx(feat, history, answers=None):
    return EstimationContext(feat, PROF, GEOM, CAM, answers or {}, history, None)


def closing_history(n=8, visible=(True,) * 5):
    return [estimate(k, grasp_pose(PROF, 10 + 6 * k, 20 + 2 * k), visible) for k in range(n)]


def test_continuation_continues_a_closing_finger_and_stops_when_stale():
    hist = closing_history()
    strat = ContinuationStrategy(PROF)
    got = strat.estimate(ctx(features(8, [True, True, False, True, True]), hist), [2])
    truth = grasp_pose(PROF, 10 + 6 * 8, 36)[2]
    assert set(got) == {2} and got[2].source == "continuation"
    assert np.max(np.abs(got[2].angles_deg - truth)) < 1.5
    assert 0 < got[2].confidence <= 0.8
    late = features(8 + int(FPS * 2), [True, True, False, True, True])  # hidden for 2 s > max_age_s
    assert strat.estimate(ctx(late, hist), [2]) == {}
    strat.reset()
    assert strat.estimate(ctx(features(8, [False] * 5), hist[:2]), [2]) == {}  # too little history


def test_shadow_strategy_reports_its_pattern():
    hist = closing_history()
    strat = ShadowStrategy(PROF, CAM, GEOM)
    got = strat.estimate(ctx(features(8, [True, True, False, True, True]), hist), [2])
    assert got[2].source == "shadow" and got[2].extra["pattern"] in (1, 2, 3, 4)
    assert np.all(np.isfinite(got[2].angles_deg))
    assert strat.estimate(ctx(features(8, [True] * 5, marker=None), hist), [2]) == {}



def strategies(**rows):
    names = ("ik", "shadow", "continuation", "aspect_table", "posture", "table", "hold")
    default = {"aspect_table": [0]}  # like the real one: the thumb only
    return {n: Scripted(n, rows.get(n, default.get(n, range(5)))) for n in names}


def test_combiner_picks_per_finger_and_passes_answers_on():
    comb = TemporalCombiner()
    strats = strategies()
    vis = [True] * 5
    for k in range(5):
        comb.combine(ctx(features(k, vis), []), strats)
    got = comb.combine(ctx(features(5, [True, True, False, True, True]), []), strats)
    assert {r: a.source for r, a in got.items()} == {0: "ik", 1: "ik", 2: "shadow", 3: "ik", 4: "ik"}
    assert got[2].why == "recent"
    fingers, answers_seen = strats["shadow"].calls[-1]
    assert fingers == [2] and set(answers_seen) == {0, 1, 3, 4}  # the visible answers come first
    # hidden for longer than max_age_s -> tables; the thumb goes to aspect_table, fingers to table
    t_late = 5 + int(FPS * 1.5)
    strats = strategies()
    got = comb.combine(ctx(features(t_late, [False, True, False, True, True]), []), strats)
    assert got[2].source == "table" and got[2].why == "stale"
    assert got[0].source == "aspect_table"


def test_combiner_silhouette_change_and_fallbacks():
    comb = TemporalCombiner()
    strats = strategies(shadow=[], continuation=[])  # temporal strategies cannot answer
    comb.combine(ctx(features(0, [True] * 5), []), strats)
    got = comb.combine(ctx(features(1, [True, False, True, True, True]), []), strats)
    assert got[1].source == "table" and got[1].why == "recent"  # fell through to the tables
    comb.reset()
    strats = strategies()
    comb.combine(ctx(features(0, [True] * 5, sil(20000, 700)), []), strats)
    got = comb.combine(ctx(features(1, [True, False, True, True, True], sil(15000, 700)), []), strats)
    assert got[1].source == "table" and got[1].why == "silhouette"
    strats = strategies(ik=[], table=[], aspect_table=[])
    got = comb.combine(ctx(features(2, [True] * 5), []), strats)
    assert all(a.source == "hold" for a in got.values())  # nothing else answered
    best = TemporalCombiner(BEST_POLICY)
    got = best.combine(ctx(features(0, [True, False, False, False, False]), []), strategies(aspect_table=[]))
    assert {got[r].source for r in range(1, 5)} == {"posture"}
