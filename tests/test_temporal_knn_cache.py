"""CoherentKnn: exact k nearest neighbours from a block cut between frames, and the posture prior's use of it."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from test_temporal_posture import ctx_for

from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.temporal.knn_cache import CoherentKnn
from glovedrv.temporal.posture import PostureStrategy, build_posture_model

PROF = load_hand_profile("default_right")
CAM = load_camera_profile("webcam_640x480")


def walk(rng, start, n, step):
    """A query that drifts like a frame-to-frame posture query, with a few jumps."""
    q = np.array(start, dtype=float)
    out = []
    for i in range(n):
        q = q + rng.normal(0.0, step, q.shape) if i % 25 else rng.normal(0.0, 1.5, q.shape)  # every 25th: a jump
        out.append(q.copy())
    return out


@pytest.fixture(scope="module")
def tree():
    rng = np.random.default_rng(5)
    return cKDTree(rng.normal(size=(20000, 8)), leafsize=64)


def test_answers_equal_the_tree_and_mostly_come_from_the_block(tree):
    knn = CoherentKnn(32)
    rng = np.random.default_rng(1)
    for q in walk(rng, np.zeros(8), 200, 0.05):
        dist, idx = knn.query(tree, "a", q)
        want_d, want_i = tree.query(q, k=32)
        assert np.array_equal(idx, want_i)
        assert np.allclose(dist, want_d, rtol=0, atol=1e-12)
        knn.prepare()
    assert knn.hits > 100 and knn.misses >= 8  # the block answered most frames; every jump walked the tree


def test_with_prepare_a_query_without_a_block_walks_the_tree(tree):
    knn = CoherentKnn(16)
    knn.prepare()  # a caller that cuts blocks between frames: walks fetch k
    for q in walk(np.random.default_rng(2), np.zeros(8), 30, 0.5):
        assert np.array_equal(knn.query(tree, (), q)[1], tree.query(q, k=16)[1])
    assert knn.hits == 0 and knn.misses == 30


def test_without_prepare_a_walk_keeps_more_neighbours_as_the_block(tree):
    knn = CoherentKnn(32)  # batch use: never prepared
    for q in walk(np.random.default_rng(6), np.zeros(8), 200, 0.02):
        dist, idx = knn.query(tree, "a", q)
        want_d, want_i = tree.query(q, k=32)
        assert np.array_equal(idx, want_i)
        assert np.allclose(dist, want_d, rtol=0, atol=1e-12)
    assert knn.hits > 100 and knn.misses >= 8  # most from the walks' blocks; every jump walked the tree


class CountingTree(cKDTree):
    """A cKDTree that records the distance bound of each query."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.bounds = []

    def query(self, x, k=1, **kwargs):
        self.bounds.append(kwargs.get("distance_upper_bound", np.inf))
        return super().query(x, k=k, **kwargs)


def test_a_walk_without_blocks_is_bounded_by_the_last_answer_and_answers_as_the_tree():
    rng = np.random.default_rng(7)
    data = rng.normal(size=(20000, 8))
    counting, plain = CountingTree(data, leafsize=64), cKDTree(data, leafsize=64)
    knn = CoherentKnn(32, batch_factor=1)  # no blocks: every query walks
    for q in walk(np.random.default_rng(3), np.zeros(8), 120, 0.05):
        dist, idx = knn.query(counting, "a", q)
        want_d, want_i = plain.query(q, k=32)
        assert np.array_equal(idx, want_i) and np.array_equal(dist, want_d)  # the same walk, pruned: bit-equal
        assert np.isfinite(dist).all()
    bounds = np.array(counting.bounds)
    assert np.isinf(bounds[0]) and np.isfinite(bounds[1:]).all()  # after the first query every walk is bounded
    assert knn.hits == 0


def test_a_tree_without_a_bounded_query_is_asked_plainly():
    from glovedrv.temporal.posture_trees import BruteKnn, ColumnBlocks

    rng = np.random.default_rng(8)
    data = rng.normal(size=(3000, 6))
    brute, kd = BruteKnn(ColumnBlocks([data[:, :4], data[:, 4:]])), cKDTree(data)
    knn = CoherentKnn(16)
    for q in walk(np.random.default_rng(9), np.zeros(6), 20, 0.05):
        assert np.array_equal(knn.query(brute, "a", q)[1], kd.query(q, k=16)[1])


def test_a_block_is_not_used_for_another_key_or_tree(tree):
    knn = CoherentKnn(16)
    q = np.full(8, 0.1)
    knn.query(tree, "a", q)
    knn.prepare()
    other = cKDTree(tree.data[::-1].copy(), leafsize=64)  # same points, other indices
    assert np.array_equal(knn.query(other, "a", q)[1], other.query(q, k=16)[1])
    knn.prepare()
    assert np.array_equal(knn.query(tree, "b", q)[1], tree.query(q, k=16)[1])
    assert knn.hits == 0
    knn.prepare()
    knn.query(tree, "b", q + 1e-3)
    assert knn.hits == 1
    knn.reset()
    knn.query(tree, "b", q)
    assert knn.hits == 1  # reset dropped the block


def test_a_query_beyond_the_margin_walks_the_tree(tree):
    knn = CoherentKnn(16, cap=0.2)
    q = np.zeros(8)
    knn.query(tree, "a", q)
    knn.prepare()
    far = q + 0.5  # |far - q| = 1.41 > the margin
    assert np.array_equal(knn.query(tree, "a", far)[1], tree.query(far, k=16)[1])
    assert knn.misses == 2 and knn.hits == 0


def test_posture_answers_are_the_same_with_and_without_after_frame():
    model = build_posture_model(PROF, CAM, n=600, seed=11)
    plain = PostureStrategy(PROF, model, k=16)
    plain._knn.batch_factor = 1  # every query walks the tree for k
    cached = PostureStrategy(PROF, model, k=16)  # blocks cut between frames
    batch = PostureStrategy(PROF, model, k=16)  # no after_frame: blocks kept from the walks
    rng = np.random.default_rng(4)
    base = 10
    vis = [True, True, False, True, False]
    for i in range(60):
        j = base if i % 20 else int(rng.integers(len(model.angles_deg)))  # mostly one posture, sometimes another
        ctx = ctx_for(model, j, vis, {})
        a, b, c = plain.estimate(ctx, [2, 4]), cached.estimate(ctx, [2, 4]), batch.estimate(ctx, [2, 4])
        cached.after_frame(())
        assert a.keys() == b.keys() == c.keys() == {2, 4}
        for r in a:
            assert np.allclose(a[r].angles_deg, b[r].angles_deg, rtol=0, atol=1e-9)
            assert np.allclose(a[r].angles_deg, c[r].angles_deg, rtol=0, atol=1e-9)
    assert cached._knn.hits > 30 and batch._knn.hits > 30 and plain._knn.hits == 0
