"""The hidden thumb's grasp prior (``aspect_prior``): the posterior against a brute-force one, the fold of the
long fingers, end to end through the combiner."""

from __future__ import annotations

import numpy as np
import pytest
from test_estimation_estimator import const_set, features

from glovedrv.hookspecs import ComponentContext
from glovedrv.joints import PIP
from glovedrv.limits import JointLimits
from glovedrv.pipeline import EstimationPipeline, build_strategies
from glovedrv.plugins import collect, get_plugin_manager
from glovedrv.synergy import grasp_pose
from glovedrv.temporal.combiner import BEST_POLICY, THESIS_POLICY, CombinerPolicy, TemporalCombiner
from glovedrv.temporal.thumb_prior import AspectPriorStrategy, ThumbPriorSettings, hand_state, posterior

S = ThumbPriorSettings()
REG = collect(get_plugin_manager(load_entrypoints=False))


def brute_posterior(total, fold, tucked, s=S, step=1.5):
    """The posterior mean by summing the mixture prior x the reading's likelihood over a fine grid."""
    g = np.arange(-60.0, 160.0, step)
    cm, mp, ip = np.meshgrid(g, g, g, indexing="ij")
    obj, fol, tuck = (np.asarray(x) for x in (s.object_deg, s.folded_deg, s.tucked_deg))
    comps = ((s.relaxed_weight, np.asarray(s.relaxed_mean_deg), np.asarray(s.relaxed_sd_deg)),
             (1 - s.relaxed_weight, obj + fold * (fol - obj) + tucked * (tuck - obj), np.asarray(s.palm_sd_deg)))
    dens = []
    for w, mu, sd in comps:
        z = sum(((x - m) / d) ** 2 for x, m, d in zip((cm, mp, ip), mu, sd, strict=True))
        dens.append(w * np.exp(-0.5 * z) / np.prod(sd))
    like = np.exp(-0.5 * ((cm + mp + ip - total) / s.reading_sd_deg) ** 2)
    wts = [d * like for d in dens]
    tot = sum(w.sum() for w in wts)
    mean = np.array([sum((w * x).sum() for w in wts) / tot for x in (cm, mp, ip)])
    return mean, wts[1].sum() / tot


@pytest.mark.parametrize(("total", "fold", "tucked"),
                         [(40.0, 0.0, 0.0), (95.0, 0.3, 0.0), (120.0, 1.0, 0.0), (170.0, 0.6, 0.0), (160.0, 0.0, 1.0)])
def test_posterior_is_the_mixture_posterior_mean(total, fold, tucked):
    got, p_opp = posterior(total, fold, tucked, S)
    want, p_want = brute_posterior(total, fold, tucked)
    assert np.abs(got - want).max() < 0.3
    assert p_opp == pytest.approx(p_want, abs=0.01)


def test_the_reading_chooses_the_component():
    relaxed, p_low = posterior(40.0, 0.5, 0.0, S)
    opposed, p_high = posterior(150.0, 0.5, 0.0, S)
    assert p_low < 0.2 < 0.95 < p_high
    assert relaxed[0] < 30.0 < 50.0 < opposed[0]


def test_folded_fingers_bend_the_thumbs_mp_and_ip():
    around, _ = posterior(120.0, 0.0, 0.0, S)
    folded, _ = posterior(120.0, 1.0, 0.0, S)
    assert folded[1] > around[1] + 5 and folded[2] > around[2] + 5
    assert folded[0] < around[0]  # the same reading: less of it left to CM palmar
    tucked, _ = posterior(160.0, 0.0, 1.0, S)  # behind an open hand: across the palm
    assert all(t > f + 4 for t, f in zip(tucked, posterior(160.0, 1.0, 0.0, S)[0], strict=True))


def test_hand_state_of_the_long_fingers():
    a = np.zeros((5, 4))
    a[1:, PIP] = [5.0, 3.0, 8.0, 4.0]  # straight: a hidden thumb is tucked into the palm
    assert hand_state(a, S) == (0.0, 1.0)
    a[1:, PIP] = [5.0, 3.0, 20.0, 20.0]
    assert hand_state(a, S)[1] == pytest.approx(0.5)
    a[1:, PIP] = [5.0, 10.0, 95.0, 90.0]  # scissors: ring and little folded
    assert hand_state(a, S)[0] == 1.0
    a[1:, PIP] = 50.0  # around an object
    assert hand_state(a, S)[0] == 0.0
    a[1:, PIP] = [70.0, 80.0, 70.0, 60.0]
    assert hand_state(a, S)[0] == pytest.approx((75.0 - 60.0) / 30.0)
    a[1:, PIP] = [5.0, 10.0, 70.0, 66.0]  # a gesture: two fingers out, two part-way folded
    assert hand_state(a, S)[0] == pytest.approx(min((68.0 - 7.5 - 20.0) / 30.0, 1.0))
    a[1:, PIP] = [5.0, 10.0, 45.0, 40.0]
    assert hand_state(a, S)[0] == pytest.approx((42.5 - 7.5 - 20.0) / 30.0)


def pipeline(hand, camera, tables, stale):
    ctx = ComponentContext(hand, camera, {"policy": "tables"})
    combiner = TemporalCombiner(CombinerPolicy(recent=(), out_of_view=(), stale=stale))
    return EstimationPipeline(ctx, None, build_strategies(ctx, REG), combiner, tables=tables, find=False)


def test_hidden_thumb_end_to_end(hand, geom, camera):
    tables = const_set(hand, total=150.0)
    vis = [False, True, True, True, True]
    thesis = pipeline(hand, camera, tables, ("aspect_table", "table")).estimate_features(
        features(grasp_pose(hand, 30.0, 40.0), geom, camera, vis))
    pipe = pipeline(hand, camera, tables, ("aspect_prior", "aspect_table", "table"))
    folded = grasp_pose(hand, np.array([10.0, 10.0, 95.0, 95.0]), 40.0)  # seen long fingers: ring, little folded
    first = pipe.estimate_features(features(folded, geom, camera, vis, seq=0))
    st = first.fingers["thumb"]
    assert st.source == "aspect_table" and not st.visible
    t = first.angles_deg[0]
    want, _ = posterior(150.0, 0.5, 0.0, S)  # no history yet: halfway between around an object and folded
    assert np.allclose(t[[0, 2, 3]], np.clip(want, 0, [90, 60, 80]), atol=1e-6)
    assert np.isfinite(first.angles_deg).all()
    assert t[1] == pytest.approx(float(JointLimits.from_profile(hand).thumb_radial(t[0] + t[2] + t[3])))  # eq. 4.8
    second = pipe.estimate_features(features(folded, geom, camera, vis, seq=1))  # now the folded fingers count
    assert second.angles_deg[0, 2] > t[2] and second.angles_deg[0, 3] > t[3]
    # the synergy split (IP = 4/3 MP) is not what comes out, though the reading is the same
    th = thesis.angles_deg[0]
    assert th[3] == pytest.approx(4 / 3 * th[2], abs=1e-6) and abs(t[3] - 4 / 3 * t[2]) > 5


def test_declines_without_tables(hand, geom, camera):
    pipe = pipeline(hand, camera, None, ("aspect_prior", "aspect_table", "table"))
    e = pipe.estimate_features(features(grasp_pose(hand, 30.0, 40.0), geom, camera, [False, True, True, True, True]))
    assert e.fingers["thumb"].source == "hold"


def test_declines_a_non_finite_reading(hand, geom, camera, monkeypatch):
    from glovedrv.estimation.strategy import FingerAnswer

    class Reading:
        def estimate(self, ctx, fingers):
            return {0: FingerAnswer(np.zeros(4), "aspect_table", 0.5, thumb_total_deg=float("nan"))}

    assert AspectPriorStrategy(hand, aspect=Reading()).estimate(None, [0]) == {}


def test_policies():
    assert BEST_POLICY.stale[:2] == ("aspect_prior", "aspect_table")
    assert "aspect_prior" not in THESIS_POLICY.names()
    assert "aspect_prior" in REG.strategies
