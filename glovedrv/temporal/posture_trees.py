"""The posture prior's k-d trees: one per set of answered fingers, built when first needed, within a memory budget.

A tree over the model's 100 000 postures holds its own (N, D) float64 copy of the query columns (10-15 of
them): all 32 sets of answered fingers together are ~330 MB, most of the daemon's memory when they were all
built before streaming. :class:`TreeSet` keeps at most :data:`TREE_BUDGET_BYTES` of trees (least recently used
dropped first) and, for a live stream (the daemon), builds a missing tree on a background thread while
:class:`BruteKnn` answers the same exact k-nearest query by brute force over the same columns, so no frame
waits for a build. Batch use (``glovedrv estimate``, the benches, tests) builds a missing tree on the caller's
thread, as before.
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
import numpy.typing as npt

log = logging.getLogger(__name__)

Arr = npt.NDArray[np.float64]
Key = tuple[int, ...]

# k-d tree leaf size: exact k-NN answers do not depend on it; 64 neighbours of 100 000 postures in 5-15
# dimensions were queried 10-35 % faster than with scipy's default 16 on a quiet machine (within the noise
# under load)
LEAF_SIZE = 64
# live: trees kept per model, about three of 100 000 postures (10-15 columns each)
TREE_BUDGET_BYTES = 32 * 2 ** 20
BRUTE_CHUNK = 4096  # rows per block of a brute-force distance pass (bounds its temporary memory)
BUILD_AFTER = 2  # live: a missing tree is built once this many frames asked for it (brute force until then)


class BruteKnn:
    """Exact nearest neighbours over ``data`` (N, D) by brute force, with the part of cKDTree's interface that
    :class:`~glovedrv.temporal.knn_cache.CoherentKnn` uses (``n``, ``data``, ``query``, ``query_ball_point``).

    The neighbours and their order are the tree's; distances may differ from the tree's in the last bits."""

    def __init__(self, data: Arr) -> None:
        self.data = data
        self.n = int(data.shape[0])

    def distances(self, q: Arr) -> Arr:
        """(N,) Euclidean distances of every row to ``q`` (D,)."""
        out = np.empty(self.n)
        for s in range(0, self.n, BRUTE_CHUNK):
            diff = self.data[s:s + BRUTE_CHUNK] - q
            out[s:s + len(diff)] = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        return out

    def query(self, q: Arr, k: int = 1) -> tuple[Arr, npt.NDArray[np.intp]]:
        d = self.distances(np.asarray(q, dtype=np.float64))
        k = min(int(k), self.n)
        part = np.argpartition(d, k - 1)[:k] if self.n > k else np.arange(self.n)
        order = part[np.argsort(d[part], kind="stable")]
        return d[order], order

    def query_ball_point(self, q: Arr, r: float) -> npt.NDArray[np.intp]:
        return np.flatnonzero(self.distances(np.asarray(q, dtype=np.float64)) <= r)


def tree_bytes(tree: Any) -> int:
    """What a tree holds: its data and its index array (the nodes are a few percent more)."""
    data = getattr(tree, "data", None)
    n = int(getattr(tree, "n", 0))
    return (int(data.nbytes) if data is not None else 0) + 8 * n


class TreeSet:
    """The k-d trees of one model by answered-finger set; live, least recently used first out past ``budget_bytes``.

    ``get(key, columns, live)`` returns the tree for ``key``, building it from ``columns()`` (the (N, D) query
    columns) when missing: on the caller's thread, or with ``live`` on a background thread, returning a
    :class:`BruteKnn` over the same columns until it is ready. Once used live, the set keeps to its budget
    (a batch caller then rebuilds a dropped tree: the same tree, the same answers). Thread-safe.
    """

    def __init__(self, budget_bytes: int = TREE_BUDGET_BYTES) -> None:
        self.budget_bytes = int(budget_bytes)
        self._trees: OrderedDict[Key, Any] = OrderedDict()
        self._asked: dict[Key, int] = {}  # live: how many frames asked for each missing tree
        self._pending: dict[Key, BruteKnn] = {}  # being built in the background: answered by brute force
        self._queue: list[tuple[Key, Callable[[], Arr]]] = []
        self._lock = threading.Lock()
        self._idle = threading.Event()
        self._idle.set()
        self._worker: threading.Thread | None = None
        self._stop = threading.Event()
        self.live = False  # used by a live stream: keep to the budget
        self.built = 0  # trees built so far (a rebuilt evicted tree counts again)
        self.evicted = 0

    def __len__(self) -> int:
        return len(self._trees)

    def __contains__(self, key: object) -> bool:
        return key in self._trees

    def keys(self) -> list[Key]:
        with self._lock:
            return list(self._trees)

    def nbytes(self) -> int:
        with self._lock:
            return sum(tree_bytes(t) for t in self._trees.values())

    def stop(self) -> None:
        """End background building at the next tree (its model is being let go)."""
        self._stop.set()

    def join(self, timeout_s: float) -> None:
        """Wait at most ``timeout_s`` for the background builder to end (after :meth:`stop`)."""
        t = self._worker
        if t is not None:
            t.join(timeout_s)

    def wait_idle(self, timeout_s: float | None = None) -> bool:
        """Block until no background build is queued or running; False on timeout."""
        return self._idle.wait(timeout_s)

    def get(self, key: Key, columns: Callable[[], Arr], live: bool = False) -> Any:
        with self._lock:
            t = self._trees.get(key)
            if t is not None:
                self._trees.move_to_end(key)
                return t
            brute = self._pending.get(key)
            if brute is not None:
                return brute
        data = columns()
        if not live:
            return self._insert(key, _build(data))
        brute = BruteKnn(data)
        with self._lock:
            self._asked[key] = n = self._asked.get(key, 0) + 1
            if n < BUILD_AFTER:  # a set of fingers seen once in a while: brute force, no tree
                return brute
            brute = self._pending.setdefault(key, brute)
        self._enqueue(key, lambda: data)
        return brute

    def prefetch(self, keys: Iterable[Key], columns: Callable[[Key], Arr]) -> None:
        """Queue background builds of ``keys`` (those not built yet), in order, as many as fit the budget; the
        columns are computed on the builder's thread too."""
        for key in keys:
            self._enqueue(key, lambda key=key: columns(key))

    def _enqueue(self, key: Key, columns: Callable[[], Arr]) -> None:
        with self._lock:
            self.live = True
            if key in self._trees or any(k == key for k, _ in self._queue):
                return
            self._queue.append((key, columns))
            self._idle.clear()
            if self._worker is None or not self._worker.is_alive():
                self._worker = threading.Thread(target=self._work, name="glovedrv-posture-trees", daemon=True)
                self._worker.start()

    def _work(self) -> None:
        while True:
            with self._lock:
                if not self._queue or self._stop.is_set():
                    self._queue.clear()
                    self._pending.clear()
                    self._worker = None
                    self._idle.set()
                    return
                key, columns = self._queue.pop(0)
                brute = self._pending.get(key)
                used = sum(tree_bytes(t) for t in self._trees.values())
            try:
                data = brute.data if brute is not None else columns()
                if brute is None and used + data.nbytes + 8 * len(data) > self.budget_bytes:
                    continue  # a prefetch that would not fit: left for when a frame needs it
                tree = _build(data)
            except Exception:  # noqa: BLE001 - the brute force keeps answering; try again on next need
                log.exception("building a posture k-d tree failed")
                with self._lock:
                    self._pending.pop(key, None)
                continue
            self._insert(key, tree)
            with self._lock:
                self._pending.pop(key, None)

    def _insert(self, key: Key, tree: Any) -> Any:
        with self._lock:
            self._trees[key] = tree
            self._trees.move_to_end(key)
            self.built += 1
            while self.live and len(self._trees) > 1 \
                    and sum(tree_bytes(t) for t in self._trees.values()) > self.budget_bytes:
                old, _ = self._trees.popitem(last=False)
                self.evicted += 1
                log.debug("posture k-d tree %s dropped (memory budget %d MiB)", old, self.budget_bytes >> 20)
        return tree


def _build(data: Arr) -> Any:
    from scipy.spatial import cKDTree

    return cKDTree(data, leafsize=LEAF_SIZE)
