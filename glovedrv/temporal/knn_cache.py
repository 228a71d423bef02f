"""Exact k nearest neighbours for a query that moves little from frame to frame.

The posture prior (:mod:`glovedrv.temporal.posture`) asks a k-d tree over 100 000 postures for the 64
nearest to each frame's query. In the daemon that query is the single most expensive step of the
estimate stage: the tree's nodes are cold by the time the next frame comes (docs/daemon.md, "Idle
gap"). :class:`CoherentKnn` moves the tree walk off the latency path without changing any answer:

- after a frame's output is out (``prepare``), it collects every point within ``R = d_k + 2 m`` of that
  frame's query ``q0`` (``d_k``: the distance of its k-th neighbour; ``m``: a margin from the recent
  frame-to-frame steps of the query) into one small contiguous block;
- the next query ``q`` with ``|q - q0| <= m`` is answered by brute force over that block. It is exact:
  the k neighbours of ``q0`` lie within ``d_k + |q - q0|`` of ``q``, so ``q``'s own k-th distance is at
  most that, and every point that close to ``q`` is within ``d_k + 2 |q - q0| <= R`` of ``q0``;
- any other query (moved further, another tree, no block yet) walks the tree; after a query to the same
  tree, bounded by ``d_k + |q - q0|`` (``q``'s k-th neighbour is at most that far, by the same argument), so
  the walk skips the branches beyond it: the same answer, fewer nodes visited.

Batch use (``glovedrv estimate``: frames back to back, :meth:`CoherentKnn.prepare` never called) has no idle
time in which to cut a block. There a walk fetches ``batch_factor`` x k neighbours of ``q0`` instead and keeps
them as the block: every point nearer ``q0`` than the last of them (``d_K``) is in it, so by the same
argument a next query within ``(d_K - d_k) / 2`` of ``q0`` is answered from it exactly.

Distances come out of a different summation order than the tree's, so they may differ in the last
bits; neighbour sets and order are the same except for exact distance ties at the k-th place.
"""

from __future__ import annotations

import math
import sys
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

Arr = npt.NDArray[np.float64]
BATCH_FACTOR = 4  # batch use (no prepare between queries): a walk fetches this many x k neighbours as the block


def _is_kd_tree(tree: Any) -> bool:
    """A scipy cKDTree (its query takes ``distance_upper_bound``; other trees, e.g. the brute force stand-in of
    :mod:`glovedrv.temporal.posture_trees`, are asked plainly). No tree was built when scipy.spatial is not loaded."""
    spatial = sys.modules.get("scipy.spatial")
    return spatial is not None and isinstance(tree, spatial.cKDTree)


@dataclass(frozen=True)
class _Block:
    tree: Any  # the cKDTree the block was cut from (identity: a rebuilt tree invalidates it)
    key: Any
    centre: Arr  # (D,) the query it was built around
    margin: float  # queries within this distance of ``centre`` are answered from the block
    idx: npt.NDArray[np.intp]  # (n,) tree indices of the points in the ball
    data: Arr  # (n, D) their coordinates, contiguous
    radius: float = math.inf  # every point of the tree nearer ``centre`` than this is in the block
    cut: bool = False  # cut between frames (prepare), not kept from a walk


class CoherentKnn:
    """``query(tree, key, q)`` = ``tree.query(q, k)`` (exact), cheap when ``q`` is near the last query of
    the same ``key`` once :meth:`prepare` has run in between -- or, for a caller that never calls it, near the
    last query that walked the tree (``batch_factor`` x k neighbours kept from that walk).

    ``grow`` x the largest of the last ``steps`` frame-to-frame moves of the query is the margin
    (at least ``floor``, at most ``cap``, in the tree's units): larger margins answer more frames from
    the block but make it bigger. Measured on the demo motion's posture queries (k 64): margin 1.5 x the
    largest of the last 3 steps, capped at 0.75, answered 184 of 230 queries from blocks of a few hundred
    points (median; a cap of 1 answered 196 but made the between-frames ball query ~40 % dearer at p90).
    """

    def __init__(self, k: int, *, grow: float = 1.5, floor: float = 0.05, cap: float = 0.75, steps: int = 3,
                 batch_factor: int = BATCH_FACTOR) -> None:
        self.k = int(k)
        self.batch_factor = max(int(batch_factor), 1)
        self._prepared = False  # prepare() was called: blocks are cut between frames, walks fetch k
        self.grow, self.floor, self.cap = float(grow), float(floor), float(cap)
        self._steps: deque[float] = deque(maxlen=max(int(steps), 1))
        self._block: _Block | None = None
        self._last: tuple[Any, Any, Arr, float] | None = None  # (tree, key, q, k-th distance) of the last query
        self.hits = 0  # queries answered from a block
        self.misses = 0  # queries that walked the tree

    def reset(self) -> None:
        self._steps.clear()
        self._block = None
        self._last = None

    def query(self, tree: Any, key: Any, q: Arr) -> tuple[Arr, npt.NDArray[np.intp]]:
        """(distances (k,), indices (k,)) of the k nearest points of ``tree`` to ``q``, nearest first."""
        k = min(self.k, int(tree.n))
        last = self._last
        if last is not None and last[0] is tree and last[1] == key:
            self._steps.append(float(np.sqrt(np.dot(q - last[2], q - last[2]))))
        b = self._block
        got = None
        if b is not None and b.tree is tree and b.key == key and len(b.idx) >= k:
            off = q - b.centre
            if float(np.sqrt(np.dot(off, off))) <= b.margin:
                diff = b.data - q
                d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
                part = np.argpartition(d, k - 1)[:k] if len(d) > k else np.arange(len(d))
                order = part[np.argsort(d[part], kind="stable")]
                got = d[order], b.idx[order]
                self.hits += 1
        if got is None:
            got = self._walk(tree, key, q, k, last, b)
            self.misses += 1
        self._last = (tree, key, np.array(q, dtype=np.float64), float(got[0][-1]))
        return got

    def _walk(self, tree: Any, key: Any, q: Arr, k: int, last: tuple[Any, Any, Arr, float] | None,
              b: _Block | None) -> tuple[Arr, npt.NDArray[np.intp]]:
        """The k nearest by a walk of ``tree``. Bounded, for a scipy cKDTree, by what the last query of the same tree
        and key says. Until :meth:`prepare` is first called (batch use), the walk fetches ``batch_factor`` x k
        neighbours and keeps them as the block: the next queries within half the gap between the k-th and the
        last of them are answered from it (the ball argument of the module docstring with that gap)."""
        same = last is not None and last[0] is tree and last[1] == key
        kd = _is_kd_tree(tree)
        kk = min(int(tree.n), k * self.batch_factor) if kd and not self._prepared else k
        bound = math.inf
        if kd and b is not None and b.tree is tree and b.key == key and kk <= len(b.idx):
            off = q - b.centre  # the block's kk neighbours of its centre: within its radius + |q - centre| of q
            bound = b.radius + float(np.sqrt(np.dot(off, off)))
        if kd and same and kk == k:
            assert last is not None
            bound = min(bound, last[3] + self._steps[-1])  # the last query's k neighbours: its k-th + this step
        dist = idx = None
        if math.isfinite(bound):  # bounded: the same neighbours, the branches beyond skipped
            dist, idx = tree.query(q, k=kk, distance_upper_bound=bound * (1.0 + 1e-9) + 1e-12)
            dist, idx = np.atleast_1d(dist), np.atleast_1d(idx)
            if not np.isfinite(dist[-1]):  # rounding left one out (never seen): unbounded
                dist = None
        if dist is None or idx is None:
            dist, idx = tree.query(q, k=kk)
            dist, idx = np.atleast_1d(dist), np.atleast_1d(idx)
        if kk > k:
            margin = 0.5 * (float(dist[-1]) - float(dist[k - 1]))
            if margin > 0:  # (strictly inside: a point at exactly the last distance may have been left out)
                self._block = _Block(tree, key, np.array(q, dtype=np.float64), margin * (1.0 - 1e-9) - 1e-12,
                                     idx, np.ascontiguousarray(tree.data[idx]), float(dist[-1]))
        return dist[:k], idx[:k]

    def prepare(self) -> None:
        """Cut the block around the last query (call between frames, off the latency path)."""
        self._prepared = True
        last = self._last
        if last is None:
            return
        tree, key, q, dk = last
        b = self._block
        if b is not None and b.tree is tree and b.key == key and b.cut and np.array_equal(b.centre, q):
            return  # no new query since the block was cut
        m = min(max(self.grow * max(self._steps, default=self.cap), self.floor), self.cap)
        r = dk + 2.0 * m
        idx = np.asarray(tree.query_ball_point(q, r * (1.0 + 1e-9) + 1e-12), dtype=np.intp)
        self._block = _Block(tree, key, q, m, idx, np.ascontiguousarray(tree.data[idx]), r, True)
