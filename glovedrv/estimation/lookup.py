"""Look-ups in one kind of table: eq. 3.1 (bilinear in A, P) and eq. 3.4 (linear between keys).

:class:`TableStack` holds the tables of one kind on a grid of keys (the kind's own
key, optionally the wrist tilt); :func:`fill_empty` is §7's neighbour filling. The
on-disk format and its validation live in :mod:`glovedrv.estimation.tables`.
"""

from __future__ import annotations

import bisect
import itertools
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Arr = npt.NDArray[np.float64]

FULL_COUNT = 3.0  # sample weight at which a cell counts as fully trusted
FILLED_QUALITY = 0.2  # a cell filled from neighbours is worth this much of a sampled one


# ---------------------------------------------------------------- one kind: a stack of tables

@dataclass(frozen=True)
class TableStack:
    """Tables of one kind on a grid of keys (C order, last key axis fastest).

    ``key_axes``: names, the kind's own key first (``thumb_total_deg`` / ``aspect``),
    optionally ``pitch_deg``, ``roll_deg`` (the wrist tilt the tables were made at).
    ``key_grid``: one strictly increasing 1-D array per axis; n = product of their
    lengths. ``area``/``perimeter``: (n, na) / (n, np) cell centres; ``values``,
    ``counts``: (n, na, np).
    """

    kind: str
    key_axes: tuple[str, ...]
    key_grid: tuple[Arr, ...]
    area: Arr
    perimeter: Arr
    values: Arr
    counts: Arr

    def __post_init__(self) -> None:
        shape = tuple(len(g) for g in self.key_grid)
        strides = [int(np.prod(shape[i + 1:])) for i in range(len(shape))]
        # plain-Python copies for the per-frame scalar path (list indexing beats numpy scalars), made per table
        # when first looked up: all of them at once cost ~30 MiB of Python floats and ~0.2 s at every start
        tabs: list[tuple[object, ...] | None] = [None] * self.values.shape[0]
        axes = [(g.tolist(), len(g) - 2, stride) for g, stride in zip(self.key_grid, strides, strict=True)]
        object.__setattr__(self, "_fast", (axes, tabs))

    def _fast_row(self, k: int) -> tuple[object, ...]:
        """Table ``k`` as :meth:`lookup1` reads it (made once, kept)."""
        na, np_ = self.values.shape[1:]
        a, p = self.area[k], self.perimeter[k]
        row = (float(a[0]), 1.0 / float(a[1] - a[0]), float(na - 1), na - 2, float(p[0]), 1.0 / float(p[1] - p[0]),
               float(np_ - 1), np_ - 2, self.values[k].tolist(), _quality(self.counts[k]).tolist())
        self._fast[1][k] = row  # type: ignore[attr-defined]
        return row

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.values.shape  # type: ignore[return-value]

    @property
    def key_shape(self) -> tuple[int, ...]:
        return tuple(len(g) for g in self.key_grid)

    @property
    def keys(self) -> Arr:
        """(n, d) the key tuple of every table, in table order."""
        mesh = np.meshgrid(*self.key_grid, indexing="ij")
        return np.stack([m.reshape(-1) for m in mesh], axis=-1)

    # -- eq. 3.1, vectorised
    def lookup_table(self, k: npt.ArrayLike, area: npt.ArrayLike, perimeter: npt.ArrayLike) -> tuple[Arr, Arr]:
        """eq. 3.1 in table(s) ``k`` at (area, perimeter): bilinear between the four surrounding cell
        centres (outside the centres: the border value). Returns (value, confidence), broadcast shape."""
        k, a, p = np.broadcast_arrays(np.asarray(k, dtype=np.intp), np.asarray(area, float),
                                      np.asarray(perimeter, float))
        na, np_ = self.values.shape[1:]
        a0, da = self.area[k, 0], self.area[k, 1] - self.area[k, 0]
        p0, dp = self.perimeter[k, 0], self.perimeter[k, 1] - self.perimeter[k, 0]
        fa_raw, fp_raw = (a - a0) / da, (p - p0) / dp
        fa, fp = np.clip(fa_raw, 0.0, na - 1.0), np.clip(fp_raw, 0.0, np_ - 1.0)
        i = np.minimum(fa.astype(np.intp), na - 2)
        j = np.minimum(fp.astype(np.intp), np_ - 2)
        s1, s2 = a0 + i * da, a0 + (i + 1) * da  # bracketing area centres
        r1, r2 = p0 + j * dp, p0 + (j + 1) * dp  # bracketing perimeter centres
        s, r = a0 + fa * da, p0 + fp * dp  # the (clamped) look-up point
        v = self.values
        tf00, tf01, tf10, tf11 = v[k, i, j], v[k, i, j + 1], v[k, i + 1, j], v[k, i + 1, j + 1]
        w00 = (r2 - r) * (s2 - s)
        w01 = (r - r1) * (s2 - s)
        w10 = (r2 - r) * (s - s1)
        w11 = (r - r1) * (s - s1)
        den = (r2 - r1) * (s2 - s1)
        val = (tf00 * w00 + tf01 * w01 + tf10 * w10 + tf11 * w11) / den
        q = _quality(self.counts)
        conf = (q[k, i, j] * w00 + q[k, i, j + 1] * w01 + q[k, i + 1, j] * w10 + q[k, i + 1, j + 1] * w11) / den
        over = np.abs(fa_raw - fa) + np.abs(fp_raw - fp)  # cells beyond the table's edge
        return val, conf / (1.0 + over)

    # -- eq. 3.4, vectorised
    def lookup(self, area: npt.ArrayLike, perimeter: npt.ArrayLike, *keys: npt.ArrayLike) -> tuple[Arr, Arr]:
        """eq. 3.1 in the tables bracketing the keys, then eq. 3.4 linearly between them (multilinearly
        when there are tilt axes). Keys outside the grid use its edge. One key per axis. -> (value, conf)."""
        if len(keys) != len(self.key_grid):
            raise ValueError(f"{self.kind}: expected {len(self.key_grid)} keys ({', '.join(self.key_axes)})")
        arrs = np.broadcast_arrays(np.asarray(area, float), np.asarray(perimeter, float),
                                   *(np.asarray(k, float) for k in keys))
        a, p, kv = arrs[0], arrs[1], arrs[2:]
        shape = self.key_shape
        lows, highs = [], []
        for g, x in zip(self.key_grid, kv, strict=True):
            if len(g) == 1:
                lows.append(np.zeros(a.shape, np.intp))
                highs.append(np.zeros(a.shape))
                continue
            xc = np.clip(x, g[0], g[-1])
            j = np.clip(np.searchsorted(g, xc, side="right") - 1, 0, len(g) - 2)
            lows.append(j)
            highs.append((xc - g[j]) / (g[j + 1] - g[j]))  # eq. 3.4: (T - alpha) / beta
        strides = [int(np.prod(shape[i + 1:])) for i in range(len(shape))]
        val = np.zeros(a.shape)
        conf = np.zeros(a.shape)
        for corner in itertools.product((0, 1), repeat=len(shape)):
            if any(b and shape[ax] == 1 for ax, b in enumerate(corner)):
                continue
            flat = np.zeros(a.shape, np.intp)
            w = np.ones(a.shape)
            for ax, b in enumerate(corner):
                flat = flat + (lows[ax] + b) * strides[ax]
                w = w * (highs[ax] if b else 1.0 - highs[ax])
            v, c = self.lookup_table(flat, a, p)
            val += w * v
            conf += w * c
        return val, conf

    # -- the same, for one point, in plain Python (the per-frame path; tests check it equals lookup)
    def lookup1(self, area: float, perimeter: float, *keys: float) -> tuple[float, float]:
        axes, tabs = self._fast  # type: ignore[attr-defined]
        if len(keys) != len(axes):
            raise ValueError(f"{self.kind}: expected {len(axes)} keys ({', '.join(self.key_axes)})")
        base = 0
        terms: list[tuple[int, float]] = [(0, 1.0)]
        for (g, jmax, stride), x in zip(axes, keys, strict=True):
            if jmax < 0:  # a single key
                continue
            xc = g[0] if x < g[0] else (g[-1] if x > g[-1] else x)
            j = bisect.bisect_right(g, xc) - 1
            if j > jmax:
                j = jmax
            wh = (xc - g[j]) / (g[j + 1] - g[j])
            wl = 1.0 - wh
            base += j * stride
            terms = [t for f, w in terms for t in ((f, w * wl), (f + stride, w * wh))]
        val = conf = 0.0
        for k, w in terms:
            if w <= 0.0:
                continue
            row = tabs[base + k]
            a0, ia, amax, imax, p0, ip, pmax, jmax, tk, qk = row if row is not None else self._fast_row(base + k)
            fa_raw, fp_raw = (area - a0) * ia, (perimeter - p0) * ip
            fa = amax if fa_raw > amax else (0.0 if fa_raw < 0.0 else fa_raw)
            fp = pmax if fp_raw > pmax else (0.0 if fp_raw < 0.0 else fp_raw)
            i, j = int(fa), int(fp)
            if i > imax:
                i = imax
            if j > jmax:
                j = jmax
            ws, wr = fa - i, fp - j  # = (S - s1)/(s2 - s1), (R - r1)/(r2 - r1)
            vs, vr = 1 - ws, 1 - wr
            w00, w01, w10, w11 = vr * vs, wr * vs, vr * ws, wr * ws
            r0, r1, q0, q1 = tk[i], tk[i + 1], qk[i], qk[i + 1]
            v = r0[j] * w00 + r0[j + 1] * w01 + r1[j] * w10 + r1[j + 1] * w11  # eq. 3.1
            c = q0[j] * w00 + q0[j + 1] * w01 + q1[j] * w10 + q1[j + 1] * w11
            if fa != fa_raw or fp != fp_raw:  # beyond the table's edge: lower the confidence
                c /= 1.0 + abs(fa_raw - fa) + abs(fp_raw - fp)
            val += w * v  # eq. 3.4 (and its tilt analogue)
            conf += w * c
        return val, conf

    def sampled_fraction(self) -> float:
        return float((self.counts > 0).mean())


def _quality(counts: Arr) -> Arr:
    return np.where(counts > 0, np.minimum(counts / FULL_COUNT, 1.0), FILLED_QUALITY)


def fill_empty(values: Arr, counts: Arr, max_sweeps: int = 10_000) -> Arr:
    """§7: each empty cell (count 0) takes the mean of its filled 4-neighbours; repeat until all are filled.

    ``values``/``counts``: (na, np). A table with no sampled cell cannot be filled: ValueError.
    """
    v = np.array(values, dtype=float, copy=True)
    have = np.asarray(counts) > 0
    if not have.any():
        raise ValueError("table has no sampled cell")
    for _ in range(max_sweeps):
        if have.all():
            break
        pv = np.pad(np.where(have, v, 0.0), 1)
        ph = np.pad(have.astype(float), 1)
        s = pv[:-2, 1:-1] + pv[2:, 1:-1] + pv[1:-1, :-2] + pv[1:-1, 2:]
        c = ph[:-2, 1:-1] + ph[2:, 1:-1] + ph[1:-1, :-2] + ph[1:-1, 2:]
        new = ~have & (c > 0)
        v[new] = s[new] / c[new]
        have = have | new
    return v
