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
  the walk skips the branches beyond it: the same answer, fewer nodes visited (batch use, where no block is
  cut between frames, asks this way every frame).

Distances come out of a different summation order than the tree's, so they may differ in the last
bits; neighbour sets and order are the same except for exact distance ties at the k-th place.
"""

from __future__ import annotations

import sys
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

Arr = npt.NDArray[np.float64]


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


class CoherentKnn:
    """``query(tree, key, q)`` = ``tree.query(q, k)`` (exact), cheap when ``q`` is near the last query of
    the same ``key`` once :meth:`prepare` has run in between.

    ``grow`` x the largest of the last ``steps`` frame-to-frame moves of the query is the margin
    (at least ``floor``, at most ``cap``, in the tree's units): larger margins answer more frames from
    the block but make it bigger. Measured on the demo motion's posture queries (k 64): margin 1.5 x the
    largest of the last 3 steps, capped at 0.75, answered 184 of 230 queries from blocks of a few hundred
    points (median; a cap of 1 answered 196 but made the between-frames ball query ~40 % dearer at p90).
    """

    def __init__(self, k: int, *, grow: float = 1.5, floor: float = 0.05, cap: float = 0.75, steps: int = 3) -> None:
        self.k = int(k)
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
            dist = None
            if last is not None and last[0] is tree and last[1] == key and _is_kd_tree(tree):
                # the last query's k neighbours lie within its k-th distance + this step of q: a walk bounded
                # by that prunes more of the tree and finds the same k neighbours
                bound = (last[3] + self._steps[-1]) * (1.0 + 1e-9) + 1e-12
                dist, idx = tree.query(q, k=k, distance_upper_bound=bound)
                if not np.isfinite(np.atleast_1d(dist)[-1]):  # rounding left one out (never seen): unbounded
                    dist = None
            if dist is None:
                dist, idx = tree.query(q, k=k)
            got = np.atleast_1d(dist), np.atleast_1d(idx)
            self.misses += 1
        self._last = (tree, key, np.array(q, dtype=np.float64), float(got[0][-1]))
        return got

    def prepare(self) -> None:
        """Cut the block around the last query (call between frames, off the latency path)."""
        last = self._last
        if last is None:
            return
        tree, key, q, dk = last
        b = self._block
        if b is not None and b.tree is tree and b.key == key and np.array_equal(b.centre, q):
            return  # no new query since the block was cut
        m = min(max(self.grow * max(self._steps, default=self.cap), self.floor), self.cap)
        idx = np.asarray(tree.query_ball_point(q, (dk + 2.0 * m) * (1.0 + 1e-9) + 1e-12), dtype=np.intp)
        self._block = _Block(tree, key, q, m, idx, np.ascontiguousarray(tree.data[idx]))
