"""The posture prior's k-d trees: brute force answers as the tree does, live trees are built off the frame thread,
within a memory budget; and the daemon streams while a posture model is still being built."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from scipy.spatial import cKDTree
from test_daemon_doubles import FAST, ListSink, PipelineDouble, SourceDouble

from glovedrv.cli.cmd_status import format_status
from glovedrv.daemon import Daemon, DaemonConfig
from glovedrv.temporal import posture_model as pm
from glovedrv.temporal.posture_trees import BUILD_AFTER, BruteKnn, ColumnBlocks, ColumnStore, TreeSet, tree_bytes


def _data(n=3000, d=7, seed=0):
    return np.random.default_rng(seed).normal(size=(n, d))


def _blocks(data, widths=(3, 2, 1, 1)):
    """``data`` as column blocks of these widths (side by side)."""
    at = np.cumsum((0, *widths))
    return ColumnBlocks([np.ascontiguousarray(data[:, a:b]) for a, b in zip(at[:-1], at[1:], strict=True)])


def test_brute_force_finds_the_trees_neighbours_in_the_trees_order():
    data = _data()
    tree, brute = cKDTree(data, leafsize=64), BruteKnn(_blocks(data))
    np.testing.assert_array_equal(brute.data.dense(), data)
    np.testing.assert_array_equal(brute.data[np.array([5, 2]), :4], data[[5, 2], :4])
    for q in np.random.default_rng(1).normal(size=(20, data.shape[1])):
        d_t, i_t = tree.query(q, k=64)
        d_b, i_b = brute.query(q, k=64)
        np.testing.assert_array_equal(i_b, i_t)
        np.testing.assert_allclose(d_b, d_t, rtol=1e-12)
        r = 0.5 * float(d_t[40] + d_t[41])  # between two distances: no point on the boundary
        ranked = brute._last[1]
        assert sorted(brute.query_ball_point(q, r)) == sorted(tree.query_ball_point(q, r))
        assert brute._last[1] is ranked  # the ball around the last query reuses its ranking: no second pass


def _offset_data(n=20000, seed=2):
    """Columns like the posture prior's: far from the origin (log area / tolerance ~ 200), different spreads, and
    clusters (many near-equal distances)."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(40, 9)) * 3.0
    data = centres[rng.integers(0, 40, n)] + rng.normal(size=(n, 9)) * np.array([0.3, 1, 2, 0.5, 4, 1, 1, 0.2, 3])
    return data + np.array([210.0, -180.0, 12.0, 0, 0, 5.0, 0, 0, 1.0])


def test_brute_force_ranking_stays_within_its_rounding_bound():
    data = _offset_data()
    brute = BruteKnn(_blocks(data, (5, 2, 2)))
    for q in data[::997] + np.random.default_rng(3).normal(size=(len(data[::997]), data.shape[1])):
        approx, tol = brute._ranking(q)
        exact = ((data - q) ** 2).sum(axis=1)
        assert approx.dtype == np.float32 and 0 < tol < 0.05
        assert np.abs(approx.astype(np.float64) - exact).max() <= tol


def test_brute_force_matches_the_tree_on_offset_clustered_columns():
    data = _offset_data()
    tree, brute = cKDTree(data, leafsize=64), BruteKnn(_blocks(data, (5, 2, 1, 1)))
    for q in data[::499] + np.random.default_rng(4).normal(size=(len(data[::499]), data.shape[1])) * 0.5:
        for k in (1, 64, 200):
            d_t, i_t = tree.query(q, k=k)
            d_b, i_b = brute.query(q, k=k)
            np.testing.assert_array_equal(np.atleast_1d(i_b), np.atleast_1d(i_t))
            np.testing.assert_allclose(d_b, np.atleast_1d(d_t), rtol=1e-12)


def test_brute_force_ranks_every_row_exactly_when_rounding_could_hide_a_neighbour():
    data = _offset_data(n=3000)
    tree, brute = cKDTree(data), BruteKnn(_blocks(data, (5, 4)))
    brute._tol_scale = 1e3  # a bound this wide covers every candidate: only ranking all rows exactly is safe
    seen = []
    exact = brute._exact
    brute._exact = lambda rows, q: (seen.append(len(rows)), exact(rows, q))[1]
    q = data[17] + 0.1
    np.testing.assert_array_equal(brute.query(q, k=64)[1], tree.query(q, k=64)[1])
    assert seen[-1] == len(data)


def test_brute_force_on_fewer_rows_than_candidates_ranks_them_all():
    data = _data(n=100)
    tree, brute = cKDTree(data), BruteKnn(_blocks(data))
    q = data[3] * 0.5
    np.testing.assert_array_equal(brute.query(q, k=64)[1], tree.query(q, k=64)[1])


def test_brute_force_of_any_set_reads_one_shared_store():
    data = _offset_data(n=6000)
    blocks = [np.ascontiguousarray(data[:, a:b]) for a, b in ((0, 5), (5, 7), (7, 8), (8, 9))]
    store = ColumnStore(blocks)
    made = store.ready()
    assert store.ready() is made and made[1].shape == (9, 6000) and made[1].dtype == np.float32
    for pick in ((0, 2), (0, 1, 3), (0, 3, 2)):  # any subset, in any order
        cols = ColumnBlocks([blocks[i] for i in pick], store)
        dense = cols.dense()
        tree, brute = cKDTree(dense), BruteKnn(cols)
        assert brute._cols is made[1]  # no copy of the columns per set
        for q in dense[::701] + 0.3:
            np.testing.assert_array_equal(brute.query(q, k=64)[1], tree.query(q, k=64)[1])
    with pytest.raises(ValueError, match="not in the given store"):
        ColumnBlocks([blocks[0], data[:, :2]], store)


def test_brute_force_of_a_set_naming_one_block_twice_answers_as_the_tree():
    data = _offset_data(n=3000)
    blocks = [np.ascontiguousarray(data[:, a:b]) for a, b in ((0, 5), (5, 7), (7, 9))]
    cols = ColumnBlocks([blocks[0], blocks[1], blocks[1]], ColumnStore(blocks))
    dense = cols.dense()
    tree, brute = cKDTree(dense), BruteKnn(cols)
    rng = np.random.default_rng(5)
    for q in dense[::301]:
        q = q.copy()
        q[5:7] += rng.normal(size=2) * 2.0  # the first copy of the repeated block off, the second not
        np.testing.assert_array_equal(brute.query(q, k=5)[1], tree.query(q, k=5)[1])


def test_batch_use_builds_on_the_callers_thread():
    ts = TreeSet()
    t = ts.get((0,), lambda: _blocks(_data()))
    assert isinstance(t, cKDTree) and (0,) in ts and ts.get((0,), lambda: 1 / 0) is t


def test_batch_use_of_large_columns_answers_by_brute_force_until_the_set_keeps_coming(monkeypatch):
    import glovedrv.temporal.posture_trees as pt

    data = _data()
    monkeypatch.setattr(pt, "BUILD_NOW_BYTES", data.nbytes - 1)  # these columns count as large
    ts, tree = TreeSet(), cKDTree(data)
    q = data[11] + 0.05
    asks = [ts.get((3,), lambda: _blocks(data)) for _ in range(BUILD_AFTER - 1)]
    assert all(isinstance(a, BruteKnn) for a in asks) and len({id(a) for a in asks}) == 1 and (3,) not in ts
    np.testing.assert_array_equal(asks[0].query(q, k=64)[1], tree.query(q, k=64)[1])
    built = ts.get((3,), lambda: 1 / 0)  # the BUILD_AFTER-th ask: built now, on this thread, from the same columns
    assert isinstance(built, cKDTree) and (3,) in ts and ts._worker is None
    np.testing.assert_array_equal(built.query(q, k=64)[1], tree.query(q, k=64)[1])


def test_live_use_answers_by_brute_force_until_the_background_tree_is_ready():
    ts = TreeSet()
    data = _data()
    asks = [ts.get((1, 2), lambda: _blocks(data), live=True) for _ in range(BUILD_AFTER)]
    assert all(isinstance(a, BruteKnn) for a in asks) and len({id(a) for a in asks}) == 1  # one, reused
    assert ts.wait_idle(60)
    t = ts.get((1, 2), lambda: 1 / 0, live=True)
    assert isinstance(t, cKDTree)
    np.testing.assert_array_equal(t.data, data)


def test_live_trees_keep_to_the_budget_least_recently_used_first():
    one = tree_bytes(cKDTree(_data()))
    ts = TreeSet(budget_bytes=int(2.5 * one))
    for key in [(0,), (1,), (0,), (2,)]:  # (1,) is the least recently used when (2,) comes
        for _ in range(BUILD_AFTER):
            ts.get(key, lambda: _blocks(_data()), live=True)
        assert ts.wait_idle(60)
    assert sorted(ts.keys()) == [(0,), (2,)] and ts.evicted == 1 and ts.nbytes() <= ts.budget_bytes


class _BuildingWarmUp(PipelineDouble):
    """A pipeline whose warm-up is a posture-model build in progress until released."""

    def __init__(self) -> None:
        super().__init__()
        self.release = threading.Event()

    def warm_up(self) -> None:
        pm._BUILDS["newhand"] = pm.BuildProgress("newhand", 1000, 250, 0.0)
        try:
            self.release.wait(60)
        finally:
            pm._BUILDS.pop("newhand", None)


class _CountingSink(ListSink):
    def __init__(self, n: int) -> None:
        super().__init__()
        self.n, self.enough = n, threading.Event()

    def send(self, estimate) -> None:
        super().send(estimate)
        if len(self.got) >= self.n:
            self.enough.set()


def test_the_daemon_streams_while_a_posture_model_is_built_and_status_shows_its_progress():
    pipe, sink = _BuildingWarmUp(), _CountingSink(5)
    d = Daemon(SourceDouble(n=None), pipe, [sink], config=DaemonConfig(stats_interval_s=0, sink_policy=FAST,
                                                                       warm_up_s=60.0))
    try:
        with d:
            th = threading.Thread(target=d.run)
            th.start()
            assert sink.enough.wait(30)  # frames flow although the warm-up has not returned
            st = d.status()
            d.stop("test")
            th.join(10)
    finally:
        pipe.release.set()
    assert st["model_builds"][0]["profile"] == "newhand" and st["model_builds"][0]["percent"] == 25.0
    assert "posture model for newhand: building, 25 %" in format_status(st)


def test_brute_force_ranks_every_row_exactly_when_the_quick_ranking_could_miss_one(monkeypatch):
    from glovedrv.temporal import posture_trees

    monkeypatch.setattr(posture_trees, "BRUTE_SPARE", 0)  # no spare candidates: the check must fall back
    data = _data(seed=4)
    q = np.random.default_rng(5).normal(size=data.shape[1])
    d_t, i_t = cKDTree(data).query(q, k=32)
    d_b, i_b = BruteKnn(_blocks(data)).query(q, k=32)
    np.testing.assert_array_equal(i_b, i_t)
    np.testing.assert_allclose(d_b, d_t, rtol=1e-12)


def test_prebuild_builds_in_order_what_fits_the_budget_and_skips_the_rest():
    one = tree_bytes(cKDTree(_data()))
    ts = TreeSet(budget_bytes=int(2.5 * one))
    asked = []

    def columns(key):
        asked.append(key)
        return _blocks(_data(seed=len(key)))

    got = ts.prebuild([(0,), (1,), (2,)], columns)
    assert got == [(0,), (1,)] and sorted(ts.keys()) == [(0,), (1,)] and ts.evicted == 0 and ts.live
    assert isinstance(ts.get((1,), lambda: 1 / 0, live=True), cKDTree)  # built: no brute force, no rebuild
    stop = threading.Event()
    stop.set()
    assert ts.prebuild([(3,)], columns, stop) == [] and (3,) not in asked


class _PosturePipeline(PipelineDouble):
    """A pipeline double whose one strategy is a real posture prior (its warm-up as the estimator's)."""

    def __init__(self, strat) -> None:
        super().__init__()
        self.strategies = {"posture": strat}


def test_the_daemon_warm_up_starts_the_first_trees_and_says_when_they_are_built(hand, camera, tmp_path):
    from glovedrv.temporal.posture import PREFETCH, PostureStrategy

    model = pm.posture_model_for(hand, camera, n=150, cache_dir=tmp_path)
    strat = PostureStrategy(hand, model)
    assert not strat.trees_ready.is_set() and not any(k in strat._trees for k in PREFETCH)
    d = Daemon(SourceDouble(n=1), _PosturePipeline(strat), [ListSink()],
               config=DaemonConfig(stats_interval_s=0, sink_policy=FAST, warm_up_s=60.0, freeze_gc=False))
    d.warm_up()  # the trees are built on a background thread from here on, while the source opens
    assert strat.trees_ready.wait(60)
    assert all(k in strat._trees for k in PREFETCH) and strat._trees.live
    for key in PREFETCH:  # a frame with one of these sets of tips seen walks a tree, no brute force
        assert isinstance(strat._tree(key), cKDTree)
    assert (0, 1, 2, 3, 4) not in PREFETCH  # every tip seen leaves no finger to the prior: no tree needed


def test_a_set_of_tips_seen_only_in_passing_gets_no_tree():
    from glovedrv.temporal.posture_trees import RECENT_ASKS

    ts = TreeSet()
    data = _data()
    for _ in range(RECENT_ASKS):  # the stream's own set, and now and then a set seen for a frame or two
        for key in [(0,)] * (RECENT_ASKS - 2) + [(1, 2)] * 2:
            assert isinstance(ts.get(key, lambda: _blocks(data), live=True), BruteKnn) or key == (0,)
    assert ts.wait_idle(60)
    assert ts.keys() == [(0,)] and ts.built == 1  # (1, 2): 24 asks in all, never BUILD_AFTER of the last RECENT_ASKS
    assert isinstance(ts.get((1, 2), lambda: _blocks(data), live=True), BruteKnn)


def test_a_failing_first_tree_build_is_logged_and_the_prior_keeps_answering(hand, camera, tmp_path, monkeypatch,
                                                                           caplog):
    from glovedrv.temporal.posture import PREFETCH, PostureStrategy

    model = pm.posture_model_for(hand, camera, n=150, cache_dir=tmp_path)
    strat = PostureStrategy(hand, model)

    def no_memory(self, *a, **k):
        raise MemoryError("double: no memory for the first trees")

    monkeypatch.setattr(type(strat._trees), "prebuild", no_memory)
    with caplog.at_level("ERROR", logger="glovedrv.temporal.posture"):
        strat.prebuild()
        assert strat.trees_ready.wait(60)  # said, though nothing was built: nobody waits forever
    assert "building the first posture k-d trees failed" in caplog.text
    assert strat.model is model and not any(k in strat._trees for k in PREFETCH)
    assert strat._tree(PREFETCH[0]) is not None  # a frame still gets an answer (brute force, a tree later)
