"""Policy best's "held" group: a finger hidden past max_age whose silhouette has not changed since its tip
was last seen, and that the temporal strategies answered throughout, keeps its previous answer."""

from __future__ import annotations

import numpy as np
from combiner_helpers import CAM, FPS, GEOM, MARKER, PROF, Scripted

from glovedrv.estimation.strategy import EstimationContext
from glovedrv.temporal.combiner import BEST_POLICY, THESIS_POLICY, TemporalCombiner
from glovedrv.types import Features, SilhouetteFeatures

NAMES = ("ik", "shadow_plus", "continuation_plus", "aspect_table", "posture", "table", "hold",
         "shadow", "continuation")


def feat(seq, visible, area=20000.0):
    vis = np.asarray(visible, dtype=bool)
    sil = SilhouetteFeatures(0, 0, area, 0, 0, 700.0, 0, 0, 1.5)
    return Features(seq, int(seq / FPS * 1e9), (640, 480), MARKER, np.zeros((5, 2)), vis, sil)



def strats(**rows):
    return {n: Scripted(n, rows.get(n, [0] if n == "aspect_table" else range(5))) for n in NAMES}


def run(comb, s, frames):
    """frames: [(seq, visible, area)] -> the answers of the last frame."""
    for seq, vis, area in frames:
        got = comb.combine(EstimationContext(feat(seq, vis, area), PROF, GEOM, CAM, {}, (), None), s)
    return got


HIDE = [True, True, False, True, True]


def test_unchanged_silhouette_keeps_the_temporal_answer_past_max_age():
    late = int(FPS * 1.5)  # hidden 1.5 s > max_age_s (1 s)
    frames = [(0, [True] * 5, 20000.0)] + [(k, HIDE, 20000.0) for k in range(1, late + 1)]
    got = run(TemporalCombiner(BEST_POLICY), strats(), frames)
    assert got[2].source == "hold" and got[2].why == "held"
    # the thesis policy has no such group: the tables answer
    got = run(TemporalCombiner(THESIS_POLICY), strats(), frames)
    assert got[2].source == "table" and got[2].why == "stale"


def test_a_changed_silhouette_or_a_broken_chain_goes_to_the_tables():
    late = int(FPS * 1.5)
    # the silhouette changed since the tip was last seen
    frames = [(0, [True] * 5, 20000.0)] + [(k, HIDE, 17000.0) for k in range(1, late + 1)]
    got = run(TemporalCombiner(BEST_POLICY), strats(), frames)
    assert got[2].source == "posture" and got[2].why == "stale"
    # the silhouette changed for a while and came back: the tables answered in between, the chain is broken
    frames = [(0, [True] * 5, 20000.0)] + [(k, HIDE, 17000.0 if 5 <= k < 10 else 20000.0)
                                           for k in range(1, late + 1)]
    comb = TemporalCombiner(BEST_POLICY)
    got = run(comb, strats(), frames)
    assert got[2].source == "posture" and comb.last_groups[2] == "stale"
    # no temporal strategy could answer (no history): the tables did, so past max_age no hold either
    frames = [(0, [True] * 5, 20000.0)] + [(k, HIDE, 20000.0) for k in range(1, late + 1)]
    got = run(TemporalCombiner(BEST_POLICY), strats(shadow_plus=[], continuation_plus=[]), frames)
    assert got[2].source == "posture" and got[2].why == "stale"
    # the tip is seen again: the chain restarts
    comb = TemporalCombiner(BEST_POLICY)
    s = strats(shadow_plus=[], continuation_plus=[])
    run(comb, s, frames)
    s = strats()
    frames2 = [(late + 1, [True] * 5, 20000.0)] + [(k, HIDE, 20000.0) for k in range(late + 2, 2 * late + 3)]
    got = run(comb, s, frames2)
    assert got[2].source == "hold" and got[2].why == "held"
