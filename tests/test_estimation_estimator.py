"""Estimation from features: built-in strategies end to end through the pipeline (policy ``tables``), a
policy's order and declined fingers, plugin registration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from glovedrv.estimation.strategies import TableStrategy
from glovedrv.estimation.strategy import EstimationContext, FingerAnswer, OcclusionStrategy
from glovedrv.estimation.tables import TableSet, build_meta, find_tables, make_stack, save_tables
from glovedrv.geometry import hand_rotation, project, to_camera
from glovedrv.hookspecs import ComponentContext
from glovedrv.joints import FINGERS
from glovedrv.kinematics import forward
from glovedrv.limits import clamp, limit_arrays
from glovedrv.pipeline import EstimationPipeline, build_combiner, build_strategies, marker_wrist
from glovedrv.plugins import collect, get_plugin_manager
from glovedrv.synergy import grasp_pose, total_flexion_pt
from glovedrv.temporal.combiner import TABLES_POLICY, CombinerPolicy, TemporalCombiner
from glovedrv.types import Features, MarkerPose, SilhouetteFeatures

REG = collect(get_plugin_manager(load_entrypoints=False))


def make(hand, camera, tables, settings=None, strategies=None, combiner=None):
    """The pipeline's estimation step with the built-in strategies and policy ``tables`` (no table lookup)."""
    ctx = ComponentContext(hand, camera, {"policy": "tables", **(settings or {})})
    return EstimationPipeline(ctx, None, strategies if strategies is not None else build_strategies(ctx, REG),
                              combiner or build_combiner(ctx, REG, "tables"), tables=tables, find=False)


ROT = hand_rotation((5.0, -8.0, 3.0))
POS = np.array([5.0, -10.0, 340.0])


def const_set(hand, tf=200.0, total=120.0):
    """A table set answering TF = ``tf`` and T = ``total`` everywhere (full confidence)."""
    def stack(kind, keys):
        n = len(keys)
        area = np.tile(np.linspace(5000, 15000, 4), (n, 1))
        per = np.tile(np.linspace(300, 600, 4), (n, 1))
        vals = np.full((n, 4, 4), tf if kind == "total_flexion" else total)
        axis = "thumb_total_deg" if kind == "total_flexion" else "aspect"
        return make_stack(kind, (axis,), (np.asarray(keys, float),), area, per, vals, np.full(vals.shape, 9.0))
    stacks = {"total_flexion": stack("total_flexion", [0.0, 230.0]), "thumb_total": stack("thumb_total", [0.8, 2.4])}
    return TableSet(build_meta(hand.name, hand, "metric", {"method": "test"}, stacks), stacks)


def features(angles, geom, camera, visible, seq=0):
    k = camera.intrinsics
    px = project(to_camera(forward(angles, geom)[:, 3], ROT, POS), k.fx, k.fy, k.cx, k.cy)
    vis = np.asarray(visible, bool)
    px[~vis] = np.nan
    sil = SilhouetteFeatures(1e4, 1e4 * 340 ** 2, 10000.0, 500, 500 * 340, 420.0, 200, 120, 1.6)
    return Features(seq, seq * 33_000_000, (640, 480), MarkerPose(ROT, POS, np.zeros((4, 2))), px, vis, sil)


def check_estimate(est, hand):
    lo, hi = limit_arrays(hand)
    a = est.angles_deg
    assert a.shape == (5, 4) and np.all(np.isfinite(a))
    assert np.all(a >= lo - 1e-9) and np.all(a <= hi + 1e-9) and np.allclose(clamp(a, hand), a)
    d = est.to_json_dict()
    assert set(d["fingers"]) == set(FINGERS) and set(d["angles_deg"]) == set(FINGERS)
    assert all(0.0 <= d["fingers"][f]["confidence"] <= 1.0 for f in FINGERS)


def test_visible_fingers_by_ik_hidden_by_tables(hand, geom, camera):
    truth = grasp_pose(hand, np.array([10.0, 20.0, 80.0, 90.0]), 35.0)
    est = make(hand, camera, const_set(hand, tf=150.0))
    e = est.estimate_features(features(truth, geom, camera, [True, True, True, False, False]))
    check_estimate(e, hand)
    src = {f: e.fingers[f].source for f in FINGERS}
    assert src == {"thumb": "ik", "index": "ik", "middle": "ik", "ring": "table", "little": "table"}
    assert np.abs(e.angles_deg[1:3] - truth[1:3]).max() < 0.1
    assert np.abs(e.angles_deg[0] - truth[0]).max() < 1.0
    # TF 150 minus the visible fingers' flexion, split equally between ring and little (§7)
    flex = (e.angles_deg[1:, 0] + e.angles_deg[1:, 2] + e.angles_deg[1:, 3]) / 270 * 100
    assert flex[2] == pytest.approx(flex[3], abs=1e-6)
    assert total_flexion_pt(e.angles_deg, hand) == pytest.approx(150.0, abs=0.5)
    assert e.fingers["ring"].confidence > 0.9 and e.wrist is not None


def test_hidden_thumb_uses_the_aspect_tables(hand, geom, camera):
    est = make(hand, camera, const_set(hand, total=150.0))
    e = est.estimate_features(features(grasp_pose(hand, 30.0, 40.0), geom, camera, [False, True, True, True, True]))
    assert e.fingers["thumb"].source == "aspect_table"
    t = e.angles_deg[0]
    assert t[0] + t[2] + t[3] == pytest.approx(150.0, abs=0.05)
    check_estimate(e, hand)


def test_without_tables_hidden_fingers_are_held(hand, geom, camera, caplog):
    est = make(hand, camera, None)
    assert "tables build" in caplog.text
    truth = grasp_pose(hand, 20.0, 30.0)
    e1 = est.estimate_features(features(truth, geom, camera, [True] * 5))
    e2 = est.estimate_features(features(truth, geom, camera, [True, True, False, False, False], seq=1))
    assert [e2.fingers[f].source for f in FINGERS] == ["ik", "ik", "hold", "hold", "hold"]
    assert np.allclose(e2.angles_deg[2:], e1.angles_deg[2:])
    assert e2.fingers["middle"].confidence < e1.fingers["middle"].confidence
    est.reset()
    e3 = est.estimate_features(features(truth, geom, camera, [False] * 5, seq=2))
    assert all(e3.fingers[f].confidence == 0.0 for f in FINGERS)
    check_estimate(e3, hand)


class Recorder:
    """A strategy that answers the fingers in ``take`` and records what it was offered."""

    def __init__(self, name, take, value=10.0):
        self.name, self.take, self.value, self.offered = name, set(take), value, []

    def estimate(self, ctx, fingers):
        self.offered.append((list(fingers), dict(ctx.answers)))
        return {i: FingerAnswer(np.full(4, self.value), self.name, 0.5) for i in fingers if i in self.take}

    def reset(self):
        self.offered.clear()


def test_policy_order_and_declined_fingers(hand, geom, camera):
    first = Recorder("ik", take={1, 2})  # declines visible finger 3
    second = Recorder("table", take={0, 3, 4})
    assert isinstance(first, OcclusionStrategy)
    policy = CombinerPolicy(visible=("ik",), recent=(), stale=("missing", "table"), fallback=())
    est = make(hand, camera, None, strategies={"ik": first, "table": second}, combiner=TemporalCombiner(policy))
    e = est.estimate_features(features(grasp_pose(hand, 10.0, 20.0), geom, camera, [False, True, True, True, False]))
    assert first.offered[0][0] == [1, 2, 3]
    assert [(f, set(seen)) for f, seen in second.offered] == [([0, 4], {1, 2}), ([3], {0, 1, 2, 4})]
    assert [e.fingers[f].source for f in FINGERS] == ["table", "ik", "ik", "table", "table"]  # declined -> hidden
    est.reset()
    assert first.offered == []


def test_builtin_strategies_cover_the_policies_and_read_settings(hand, camera):
    assert {"ik", "aspect_table", "table", "hold"} <= set(REG.strategies)
    for name in ("best", "thesis", "tables"):
        assert REG.policies[name].names() <= set(REG.strategies), name
    assert REG.policies["tables"] is TABLES_POLICY
    t = REG.strategies["table"](ComponentContext(hand, camera, {"estimation": {"pip_from_tf": "thesis"}}))
    assert isinstance(t, TableStrategy) and t.pip_for(1, 42.0) == 42.0  # eq. 3.2: TF_i percent as degrees
    syn = TableStrategy(hand).pip_for(1, 42.0)
    a = grasp_pose(hand, syn, 0.0)[1]
    assert (a[0] + a[2] + a[3]) / 270 * 100 == pytest.approx(42.0, abs=0.05)  # the synergy inverse
    with pytest.raises(ValueError):
        REG.strategies["ik"](ComponentContext(hand, camera, {"estimation": {"ik_solver": "magic"}}))


def test_plugin_registration(hand, camera):
    from glovedrv.estimation import strategies as plug
    from glovedrv.hookspecs import ComponentContext

    got = {}
    plug.glovedrv_register_occlusion_strategies(lambda name, factory: got.__setitem__(name, factory))
    assert set(got) == {"ik", "aspect_table", "table", "hold"}
    ctx = ComponentContext(hand, camera, {"estimation": {"ik_solver": "ccd"}})
    for name, factory in got.items():
        obj = factory(ctx)
        assert obj.name == name and isinstance(obj, OcclusionStrategy)
    assert got["ik"](ctx).solver == "ccd"


def test_ccd_solver_through_the_pipeline(hand, geom, camera):
    truth = grasp_pose(hand, np.array([10.0, 25.0, 40.0, 15.0]), 30.0)
    est = make(hand, camera, find_tables(hand), settings={"estimation": {"ik_solver": "ccd"}})
    e = est.estimate_features(features(truth, geom, camera, [False, True, True, True, True]))
    assert np.abs(e.angles_deg[1:] - truth[1:]).max() < 2.0


def test_marker_wrist_equals_geometry(hand):
    for rpy in ((10, 20, 30), (-40, 5, 170), (0, -60, -20)):
        m = MarkerPose(hand_rotation(rpy), np.array([1.0, 2.0, 300.0]), np.zeros((4, 2)))
        assert np.allclose(marker_wrist(m).rotation_deg, m.wrist().rotation_deg, atol=1e-9)


def test_find_tables_in_the_store(hand, tmp_path, _isolated_store):
    assert find_tables(hand) is None or find_tables(hand).path.parts[-3:-1] == ("data", "tables")
    from glovedrv.profile.store import ProfileStore

    save_tables(const_set(hand), ProfileStore().table_dir(hand.name))
    ts = find_tables(hand)
    assert ts is not None and ts.path == ProfileStore().table_dir(hand.name)
    ctx = EstimationContext(None, hand, None, None, {}, (), ts)  # type: ignore[arg-type]
    assert ctx.wrist is None and math.isfinite(ts.total_flexion.lookup1(9000.0, 400.0, 100.0)[0])
