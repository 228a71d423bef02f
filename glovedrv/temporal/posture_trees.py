"""The posture prior's k-d trees: one per set of answered fingers, built when first needed, within a memory budget.

A tree over the model's 100 000 postures holds its own (N, D) float64 copy of the query columns (10-15 of
them): all 32 sets of answered fingers together are ~330 MB, most of the daemon's memory when they were all
built before streaming. :class:`TreeSet` keeps at most :data:`TREE_BUDGET_BYTES` of trees (least recently used
dropped first). A live stream (the daemon) has the trees it is likely to need first built from its warm-up on,
on a background thread while its source opens (:meth:`TreeSet.prebuild`); a tree it needs later is built on a
background thread once frames keep asking for it, while :class:`BruteKnn` answers the same exact k-nearest
query by brute force over the same columns, so no frame waits for a build. Batch use (``glovedrv estimate``,
the benches, tests) builds a missing tree on the caller's thread: at once for a small model, and for a large
one once frames keep asking for it (a set of tips met for a few frames is answered by brute force, which costs
about twice a tree query, instead of a ~60 ms build).
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict, deque
from collections.abc import Callable, Iterable, Sequence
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
BRUTE_SPARE = 64  # brute force: candidates ranked exactly beyond the k asked for
SAMPLE_STRIDE = 16  # brute force: every this-many-th row's rank sets the threshold of the candidates
CENTRE_STRIDE = 64  # brute force: the columns are centred on the mean of every this-many-th row
# a missing tree is built once BUILD_AFTER of the last RECENT_ASKS frames asked for it (brute force until then),
# so a set of tips that lasts a few frames, as fingers pass in front of one another, gets none: its tree would replace
# one the stream keeps coming back to. On the demo motion's sets of seen tips at 30 fps, with the 32 MiB budget and
# the trees of PREFETCH (glovedrv/temporal/posture.py) built at start: 2 trees built (and 2 dropped) per 24 s loop
# and 28 of its 720 frames answered by brute force; counting every ask since the start instead, 8-9 and 32
BUILD_AFTER = 6
RECENT_ASKS = 12
BRUTE_KEEP = 2  # brute-force columns kept for sets of fingers asked for but not built
# batch: a missing tree over at most this many bytes of columns is built at once (a few ms; the 300-posture models of
# tests); a larger one (the shipped models' 100 000 postures: ~10 MB, ~60 ms to build on a quiet machine) only once
# BUILD_AFTER of the last RECENT_ASKS frames asked for it, brute force answering until then
BUILD_NOW_BYTES = 1 << 20


class ColumnStore:
    """Every column block the sets of a model are made of, centred on a sample's mean, as one transposed float32
    matrix (W, N) with each block's squared row norms, made once on first need (:meth:`ready`; thread-safe): the
    brute force of any set of answered fingers reads it in place, so a set met for the first time costs no copy
    of its columns and no pass over them."""

    def __init__(self, blocks: Sequence[Arr]) -> None:
        self.blocks = list(blocks)
        self._where: dict[int, tuple[int, int]] = {}  # id(block) -> (its first row in the matrix, its index)
        at = 0
        for i, b in enumerate(self.blocks):
            self._where.setdefault(id(b), (at, i))
            at += int(b.shape[1])
        self.width = at
        self.n = int(self.blocks[0].shape[0])
        self.nbytes = 4 * (self.width + len(self.blocks)) * self.n
        self._lock = threading.Lock()
        self._made: tuple[Arr, Any, list[Any]] | None = None

    def first_row(self, block: Arr) -> int | None:
        """The matrix row of ``block``'s first column (None: not one of this store's blocks)."""
        got = self._where.get(id(block))
        return None if got is None else got[0]

    def ready(self) -> tuple[Arr, Any, list[Any]]:
        """(centre (W,) float64, columns (W, N) float32: each block's columns minus their centre, transposed,
        and per block the (N,) float32 squared norms of its rows there)."""
        made = self._made
        if made is None:
            with self._lock:
                made = self._made
                if made is None:
                    centre = np.concatenate([b[::CENTRE_STRIDE].mean(axis=0) for b in self.blocks])
                    cols = np.empty((self.width, self.n), dtype=np.float32)
                    norms = []
                    at = 0
                    for b in self.blocks:
                        w = int(b.shape[1])
                        part = cols[at:at + w]
                        np.subtract(b.T, centre[at:at + w, None], out=part, casting="same_kind")
                        norms.append(np.einsum("ji,ji->i", part, part))
                        at += w
                    made = self._made = (centre, cols, norms)
        return made

    def norms(self, block: Arr) -> Any:
        """(N,) float32 squared norms of ``block``'s centred rows."""
        return self.ready()[2][self._where[id(block)][1]]


class ColumnBlocks:
    """The (N, D) query columns of one tree as the blocks they are made of (each (N, d_i), side by side): brute
    force reads them in place (from ``store`` when given: a :class:`ColumnStore` holding every one of them),
    :meth:`dense` stacks them for a tree."""

    def __init__(self, blocks: list[Arr], store: ColumnStore | None = None) -> None:
        self.blocks = blocks
        self.n = int(blocks[0].shape[0])
        self.width = sum(int(b.shape[1]) for b in blocks)
        self.nbytes = 8 * self.n * self.width
        if store is not None and any(store.first_row(b) is None for b in blocks):
            raise ValueError("ColumnBlocks: a block is not in the given store")
        if store is not None and len({id(b) for b in blocks}) < len(blocks):
            store = None  # a block met twice has one place in the store: rank from a matrix of this set's own
        self.store = store

    def dense(self) -> Arr:
        return np.column_stack(self.blocks)

    def rows(self, idx: npt.NDArray[np.intp]) -> Arr:
        """(len(idx), D) the rows ``idx``, as :meth:`dense` would give them."""
        return np.concatenate([b[idx] for b in self.blocks], axis=1)

    def __getitem__(self, key: Any) -> Arr:  # data[idx] and data[idx, :d], as the callers of tree.data index it
        if isinstance(key, tuple):
            return self.rows(key[0])[(slice(None), *key[1:])]
        return self.rows(key)


class BruteKnn:
    """Exact nearest neighbours over ``data`` (:class:`ColumnBlocks`) by brute force, with the part of cKDTree's
    interface that :class:`~glovedrv.temporal.knn_cache.CoherentKnn` and the posture prior use (``n``, ``data``,
    ``query``, ``query_ball_point``).

    Every row is ranked by ``|x|^2 - 2 x.q + |q|^2`` in float32, from the columns centred on a sample's mean and
    transposed (``data.store``, a :class:`ColumnStore` shared by every set of the model, else one of its own; one
    product over all its columns, without a BLAS thread pool); the rows ranked below a threshold
    read off every :data:`SAMPLE_STRIDE`-th row's rank hold at least the candidates asked for, and the distances
    of the leading candidates are then computed exactly (float64) from the columns themselves. The float32
    ranking is off by at most ``tol`` (a bound from its rounding); when that could have left a nearer row out,
    every row is ranked exactly (never in practice). The neighbours and their order are the tree's; distances
    may differ from the tree's in the last bits. The last query's ranking is kept, so the ball around it that
    :meth:`~glovedrv.temporal.knn_cache.CoherentKnn.prepare` cuts between frames costs no second pass."""

    def __init__(self, data: ColumnBlocks) -> None:
        self.data = data
        self.n = data.n
        store = data.store
        if store is None:  # its own store: the blocks in order (the same block twice has two places)
            store = ColumnStore(data.blocks)
            firsts = [int(a) for a in np.cumsum([0, *(b.shape[1] for b in data.blocks)])[:-1]]
            norms = store.ready()[2]
        else:
            firsts = [store.first_row(b) for b in data.blocks]  # type: ignore[misc]
            norms = [store.norms(b) for b in data.blocks]
        # centred (the distances do not change), so the float32 terms are small beside the distances that matter
        centre, cols, _ = store.ready()
        self._pos = np.concatenate([np.arange(a, a + b.shape[1]) for a, b in zip(firsts, data.blocks, strict=True)])
        self._centre, self._cols = centre[self._pos], cols  # the query goes to rows _pos, the others stay 0
        sq = norms[0].copy()
        for v in norms[1:]:
            sq += v
        self._sq = sq  # (N,) |x - centre|^2 over this set's columns, float32
        self._sq_max = float(sq.max(initial=0.0))
        # the rounding of the ranking: float32 terms of W products and sums, and the cast of x and q (each within
        # eps32 relative), bounded by (W + 4) eps32 (|x|^2 + 2 |x| |q| + |q|^2) <= 2 (W + 4) eps32 (|x|^2 + |q|^2);
        # twice that again for margin
        self._tol_scale = 4.0 * (store.width + 4) * float(np.finfo(np.float32).eps)
        self._q = np.zeros(store.width, dtype=np.float32)
        self._last: tuple[Arr, Any, float] | None = None  # (query, its ranking, tol): replaced whole, never edited

    def _exact(self, rows: npt.NDArray[np.intp], q: Arr) -> Arr:
        diff = self.data.rows(rows) - q
        return np.sqrt(np.einsum("ij,ij->i", diff, diff))

    def _ranking(self, q: Arr) -> tuple[Any, float]:
        """(N,) |x - q|^2 up to rounding (within ``tol``, float32), and ``tol``."""
        last = self._last
        if last is not None and np.array_equal(last[0], q):
            return last[1], last[2]
        qc = self._q.copy()
        qc[self._pos] = q - self._centre
        qq = float(qc @ qc)
        # einsum, not BLAS: a threaded product on a busy 2-core machine was ~4x slower
        approx = self._sq - np.float32(2.0) * np.einsum("j,ji->i", qc, self._cols)
        approx += np.float32(qq)
        tol = self._tol_scale * (self._sq_max + qq + 1.0)
        self._last = (q.copy(), approx, tol)
        return approx, tol

    def _candidates(self, approx: Any, m: int) -> npt.NDArray[np.intp]:
        """``m`` rows of the least ``approx``: those below the ``m``-th least of every :data:`SAMPLE_STRIDE`-th row
        (at least ``m``: the sampled rows themselves), the least ``m`` of them."""
        sample = approx[::SAMPLE_STRIDE]
        rows = None
        if len(sample) > m:
            rows = np.flatnonzero(approx <= np.partition(sample, m - 1)[m - 1])
            if len(rows) < m:  # (only with NaN in the ranking)
                rows = None
        if rows is None:
            return np.argpartition(approx, m - 1)[:m]
        return rows[np.argpartition(approx[rows], m - 1)[:m]] if len(rows) > m else rows

    def query(self, q: Arr, k: int = 1) -> tuple[Arr, npt.NDArray[np.intp]]:
        q = np.asarray(q, dtype=np.float64)
        k = min(int(k), self.n)
        approx, tol = self._ranking(q)
        m = min(self.n, k + BRUTE_SPARE)
        rows = self._candidates(approx, m) if self.n > m else np.arange(self.n)
        d = self._exact(rows, q)
        order = np.argsort(d, kind="stable")[:k]
        # a row left out ranks at least the candidates' worst: its distance^2 is at least that - tol
        if m < self.n and not float(d[order[-1]]) ** 2 + 2.0 * tol < float(approx[rows].max()):
            rows = np.arange(self.n)  # a row left out might be as near: rank them all exactly
            d = self._exact(rows, q)
            order = np.argsort(d, kind="stable")[:k]
        return d[order], rows[order]

    def query_ball_point(self, q: Arr, r: float) -> npt.NDArray[np.intp]:
        q = np.asarray(q, dtype=np.float64)
        approx, tol = self._ranking(q)
        rows = np.flatnonzero(approx <= r * r + 2.0 * tol)
        return rows[self._exact(rows, q) <= r]


def tree_bytes(tree: Any) -> int:
    """What a tree holds: its data and its index array (the nodes are a few percent more)."""
    data = getattr(tree, "data", None)
    n = int(getattr(tree, "n", 0))
    return (int(data.nbytes) if data is not None else 0) + 8 * n


class TreeSet:
    """The k-d trees of one model by answered-finger set; live, least recently used first out past ``budget_bytes``.

    ``get(key, columns, live)`` returns the tree for ``key``, building it from ``columns()`` (the (N, D) query
    columns, :class:`ColumnBlocks`) when missing: on the caller's thread, or with ``live`` on a background
    thread, returning a :class:`BruteKnn` over the same columns until it is ready (either way, for columns over
    :data:`BUILD_NOW_BYTES`, only once :data:`BUILD_AFTER` of the last :data:`RECENT_ASKS` calls asked for
    ``key``: brute force until then). Once used live, the set keeps
    to its budget (a batch caller then rebuilds a dropped tree: the same tree, the same answers). Thread-safe.
    """

    def __init__(self, budget_bytes: int = TREE_BUDGET_BYTES) -> None:
        self.budget_bytes = int(budget_bytes)
        self._trees: OrderedDict[Key, Any] = OrderedDict()
        self._recent: deque[Key] = deque(maxlen=RECENT_ASKS)  # live: the sets of fingers the last frames asked for
        self._brutes: OrderedDict[Key, BruteKnn] = OrderedDict()  # live: the last few asked, not (yet) built
        self._pending: dict[Key, BruteKnn] = {}  # being built in the background: answered by brute force
        self._queue: list[tuple[Key, Callable[[], ColumnBlocks]]] = []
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
            return self._used()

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

    def get(self, key: Key, columns: Callable[[], ColumnBlocks], live: bool = False) -> Any:
        with self._lock:
            self._recent.append(key)
            t = self._trees.get(key)
            if t is not None:
                self._trees.move_to_end(key)
                return t
            brute = self._pending.get(key)
            if brute is not None:
                return brute
            brute = self._brutes.get(key)
        if brute is None:
            data = columns()
            if not live and data.nbytes <= BUILD_NOW_BYTES:  # small: the tree costs less than a brute-force pass
                return self._insert(key, _build(data.dense()))
            brute = BruteKnn(data)
        with self._lock:
            if self._recent.count(key) < BUILD_AFTER:  # a set of fingers seen in passing: brute force, no tree (yet)
                self._brutes[key] = brute
                self._brutes.move_to_end(key)
                while len(self._brutes) > BRUTE_KEEP:
                    self._brutes.popitem(last=False)
                return brute
            self._brutes.pop(key, None)
            if live:
                brute = self._pending.setdefault(key, brute)
        if not live:  # batch: the caller waits for its tree (the same neighbours as the brute force gave)
            return self._insert(key, _build(brute.data.dense()))
        self._enqueue(key, lambda: brute.data)
        return brute

    def prebuild(self, keys: Iterable[Key], columns: Callable[[Key], ColumnBlocks],
                 stop: threading.Event | None = None) -> list[Key]:
        """Build the trees of ``keys`` now, on the caller's thread, in order, as many as fit the budget beside the
        trees already built (a key that does not fit is skipped: a later frame that needs it builds it in the
        background). From then on the set keeps to its budget (live). ``stop`` set ends it before the next tree.
        Returns the keys of ``keys`` that are built."""
        keys = list(keys)
        with self._lock:
            self.live = True
        for key in keys:
            if (stop is not None and stop.is_set()) or self._stop.is_set():
                break
            with self._lock:
                if key in self._trees or key in self._pending:  # built, or being built for a frame that asked
                    continue
                used = self._used()
            blocks = columns(key)
            if used + blocks.nbytes + 8 * blocks.n > self.budget_bytes:
                continue
            self._insert(key, _build(blocks.dense()))
        with self._lock:
            return [k for k in keys if k in self._trees]

    def _used(self) -> int:
        """Bytes the trees hold (called with the lock held)."""
        return sum(tree_bytes(t) for t in self._trees.values())

    def _enqueue(self, key: Key, columns: Callable[[], ColumnBlocks]) -> None:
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
            try:
                blocks = brute.data if brute is not None else columns()
                tree = _build(blocks.dense())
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
            while self.live and len(self._trees) > 1 and self._used() > self.budget_bytes:
                old, _ = self._trees.popitem(last=False)
                self.evicted += 1
                log.debug("posture k-d tree %s dropped (memory budget %d MiB)", old, self.budget_bytes >> 20)
        return tree


def _build(data: Arr) -> Any:
    from scipy.spatial import cKDTree

    return cKDTree(data, leafsize=LEAF_SIZE)
