"""The combiner tells the stale group which hidden fingers were never seen since the start / last cut."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from combiner_helpers import CAM, FPS, GEOM, MARKER, PROF, Scripted

from glovedrv.estimation.strategy import EstimationContext
from glovedrv.temporal.combiner import BEST_POLICY, THESIS_POLICY, TemporalCombiner
from glovedrv.types import Features, SilhouetteFeatures


def ctx(seq, visible, settings=None, area=20000.0):
    vis = np.asarray(visible, dtype=bool)
    tips = np.where(vis[:, None], 100.0, np.nan) * np.ones((5, 2))
    feat = Features(seq, int(seq / FPS * 1e9), (640, 480), MARKER, tips, vis,
                    SilhouetteFeatures(0, 0, area, 0, 0, 700.0, 0, 0, 1.5))
    return EstimationContext(feat, PROF, GEOM, CAM, {}, (), None, settings or {})



def strategies():
    return {n: Scripted(n, (0,) if n == "aspect_table" else range(5))  # like the real one: the thumb only
            for n in ("ik", "shadow_plus", "continuation_plus", "hold", "posture", "table", "aspect_table", "shadow",
                      "continuation")}


def test_stale_strategies_learn_which_hidden_fingers_were_never_seen():
    comb = TemporalCombiner(replace(BEST_POLICY, size_adapt=False))
    s = strategies()
    got = comb.combine(ctx(0, [True, True, False, False, True], {"user": 1}), s)  # 2, 3 hidden from the start
    assert got[2].why == "stale"
    assert s["aspect_table"].seen[-1][1] == frozenset({2, 3})
    assert comb.last_never_seen == frozenset({2, 3})
    assert all(not unseen for _, unseen in s["ik"].seen)  # only the stale group is told
    comb.combine(ctx(1, [True, True, True, False, True]), s)  # finger 2 seen
    late = 1 + int(FPS * 2)  # hidden for 2 s: stale by age, but seen since the start
    s = strategies()
    comb.combine(ctx(late, [True, True, False, False, True], area=26000.0), s)  # the hand changed shape
    assert comb.last_groups[2] == "stale"
    assert s["posture"].seen[-1] == ([2, 3], frozenset({3}))
    comb.combine(ctx(late + 1, [True] * 5), s)  # everything seen: empty
    comb.combine(ctx(late + 2 + int(FPS * 2), [True, False, True, True, True], area=14000.0), s)
    fingers, unseen = s["posture"].seen[-1]
    assert fingers == [1] and unseen == frozenset()
    comb.forget_motion()  # a cut: no finger has been seen since
    comb.combine(ctx(late + 100, [True, False, True, True, True], area=14000.0), s)
    assert s["posture"].seen[-1][1] == frozenset({1})
    comb.reset()
    assert comb.last_never_seen == frozenset()


def test_the_thesis_policy_passes_it_to_its_tables_too():
    comb = TemporalCombiner(THESIS_POLICY)
    s = strategies()
    comb.combine(ctx(0, [False, True, True, True, False]), s)
    assert s["aspect_table"].seen[-1][1] == frozenset({0, 4})
    assert s["table"].seen[-1] == ([4], frozenset({0, 4}))
    assert s["posture"].seen == []  # not in the thesis policy
    comb.combine(ctx(1, [True] * 5), s)
    assert comb.last_never_seen == frozenset()
