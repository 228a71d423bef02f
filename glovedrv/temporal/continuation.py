"""Hidden fingertips by continuation (docs/method.md §5): cubic fits over each finger's joint history.

Every finger's row of the (5, 4) angle array has the same layout for this purpose:

- column 0 and column 2 are the *pair* the thesis correlates: long fingers MP flexion and PIP
  (eq. 2.6 / 2.7), the thumb CM palmar and MP (the thumb analogue);
- column 1 is the *side* joint fitted by a time cubic alone: MP abduction (eq. 2.10), thumb CM radial;
- column 3 follows column 2 by the synergy: DIP = k PIP (eq. 2.2), thumb IP = k MP (eq. 2.3).

Fit of one finger (:func:`fit_finger`), over the last n history frames ``j = 0..n-1`` (t0 = 0):

1. The correlation test (documented in docs/temporal.md): the pair is *ill-posed* when either joint's
   standard deviation is below ``min_joint_std_deg`` (one joint fixed, Fig. 2.9), when
   ``|Pearson r| < min_abs_correlation`` (uncorrelated scatter, Fig. 2.8), or when the normal matrix
   of either correlation cubic has a condition number above ``max_condition``.
2. Well posed: least-squares cubics y = f(x) and x = g(y) (eq. 2.6, 2.7); each frame's values are
   recomputed as y'_j = f(x_j), x'_j = g(y_j); time cubics x(t), y(t) are fitted to x', y' (eq. 2.8,
   2.9). Ill-posed: the time cubics are fitted to the raw x_j, y_j (eq. 2.11, 2.12).
3. The side joint always gets a time cubic on its raw history (eq. 2.10).

Cubics have degree ``min(3, n - 1)``; inputs are centred and scaled before fitting so the normal
equations stay well conditioned. Evaluation never goes more than ``max_extrapolation_s`` past the
newest history frame (a cubic diverges quickly outside its data), and results are clamped to the
profile's limits by the caller (:meth:`glovedrv.limits.JointLimits.clamp_finger`).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from glovedrv.profile.models import ContinuationSettings

log = logging.getLogger(__name__)

Vec = npt.NDArray[np.float64]
FingerAngles = npt.NDArray[np.float64]  # (4,) or (k, 4) degrees, one finger's joints in joint order

PAIR_X, SIDE, PAIR_Y, DERIVED = 0, 1, 2, 3


class FingerHistory:
    """The last ``maxlen`` (t, angles) frames of one finger; a frame equal to the previous is skipped."""

    def __init__(self, maxlen: int = 8, equal_tol_deg: float = 0.05) -> None:
        self._t: deque[float] = deque(maxlen=maxlen)
        self._a: deque[list[float]] = deque(maxlen=maxlen)  # four floats per frame
        self.equal_tol_deg = float(equal_tol_deg)
        self._last: list[float] | None = None  # the newest frame's angles as floats (the equality test)
        self._arrays: tuple[Vec, FingerAngles] | None = None  # arrays() until the next change

    def __len__(self) -> int:
        return len(self._t)

    def push(self, t_s: float, angles_deg: FingerAngles) -> bool:
        """Add a frame; returns False (and adds nothing) when it equals the previous one or is not newer.

        Plain-float arithmetic on the four angles (the strategies push up to a history's worth of frames
        at once when a tip hides: numpy's per-call overhead made that a ~2 ms spike)."""
        return self.push_values(t_s, np.asarray(angles_deg, dtype=float).reshape(4).tolist())

    def push_values(self, t_s: float, v: list[float]) -> bool:
        """:meth:`push` of four Python floats (``ndarray.tolist()`` of a finger's row), without numpy."""
        if not (math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2]) and math.isfinite(v[3])
                and math.isfinite(t_s)):
            return False
        last = self._last
        if last is not None and self._t:
            if t_s <= self._t[-1]:
                return False
            if max(abs(v[0] - last[0]), abs(v[1] - last[1]), abs(v[2] - last[2]),
                   abs(v[3] - last[3])) <= self.equal_tol_deg:
                return False
        self._t.append(float(t_s))
        self._a.append(v)
        self._last = v
        self._arrays = None
        return True

    def clear(self) -> None:
        self._t.clear()
        self._a.clear()
        self._last = None
        self._arrays = None

    @property
    def last_t(self) -> float | None:
        return self._t[-1] if self._t else None

    @property
    def last(self) -> FingerAngles | None:
        return np.array(self._a[-1]) if self._a else None

    def arrays(self) -> tuple[Vec, FingerAngles]:
        """``(t (n,) seconds, angles (n, 4) degrees)``, oldest first.

        Read-only, and the same two objects until the history changes: while a finger stays hidden its
        (observed-only) history does not change, and :func:`fit_fingers` reuses its last fits for them."""
        got = self._arrays
        if got is None:
            if not self._t:
                t, a = np.zeros(0), np.zeros((0, 4))
            else:
                t, a = np.fromiter(self._t, float, len(self._t)), np.array(self._a, dtype=float)
            t.flags.writeable = False
            a.flags.writeable = False
            got = self._arrays = (t, a)
        return got


def _vander(x: Vec, deg: int) -> Vec:
    return np.vander(x, deg + 1)  # highest power first


def _solve(v: Vec, y: Vec, max_condition: float) -> tuple[Vec | None, float]:
    """Least squares ``v c = y`` by normal equations; ``(None, cond)`` when too ill-conditioned.

    ``y`` may be (n,) or (n, k).
    """
    m = v.T @ v
    cond = float(np.linalg.cond(m))
    if not np.isfinite(cond) or cond > max_condition:
        return None, cond
    return np.linalg.solve(m, v.T @ y), cond


@dataclass(frozen=True)
class ContinuationFit:
    """Time cubics of one finger: ``angles(t)`` for the pair and the side joint (§5).

    ``coef`` is (deg + 1, 3): columns for [pair x, side, pair y], highest power first, in the
    normalised time ``(t - t0_s) / scale_s``.
    """

    method: str  # "correlation" (eq. 2.6-2.9) or "raw" (eq. 2.11-2.12)
    reason: str  # why raw was chosen ("" for correlation)
    t0_s: float
    scale_s: float
    t_last_s: float  # newest history frame
    coef: Vec
    derived_ratio: float  # column 3 = ratio * column 2 (eq. 2.2 / 2.3)
    max_extrapolation_s: float
    times_s: Vec  # (n,) the history's frame times, oldest first

    def evaluate(self, t_s: npt.ArrayLike) -> FingerAngles:
        """Unclamped angles at time(s) ``t_s``: (4,) for a scalar, (k, 4) for an array."""
        if isinstance(t_s, (float, int)) and self.coef.shape[0] == 4:  # one time: plain floats, same arithmetic
            tau = (min(float(t_s), self.t_last_s + self.max_extrapolation_s) - self.t0_s) / self.scale_s
            c0, c1, c2, c3 = self.coef.tolist()
            v = [((tau * c0[k] + c1[k]) * tau + c2[k]) * tau + c3[k] for k in range(3)]
            return np.array([v[0], v[1], v[2], self.derived_ratio * v[2]])
        t = np.asarray(t_s, dtype=float)
        tc = np.minimum(t, self.t_last_s + self.max_extrapolation_s)
        tau = (tc - self.t0_s) / self.scale_s
        vals = ((tau[..., None] * self.coef[0] + self.coef[1]) * tau[..., None] + self.coef[2]) * tau[..., None] \
            + self.coef[3] if self.coef.shape[0] == 4 else \
            np.stack([np.polyval(self.coef[:, k], tau) for k in range(3)], axis=-1)  # (..., 3)
        out = np.empty((*t.shape, 4))
        out[..., PAIR_X] = vals[..., 0]
        out[..., SIDE] = vals[..., 1]
        out[..., PAIR_Y] = vals[..., 2]
        out[..., DERIVED] = self.derived_ratio * vals[..., 2]
        return out


def correlation_test(x: Vec, y: Vec, cfg: ContinuationSettings) -> str:
    """'' when the pair supports correlation cubics, else the reason (fixed / uncorrelated)."""
    sx, sy = float(np.std(x)), float(np.std(y))
    if sx < cfg.min_joint_std_deg or sy < cfg.min_joint_std_deg:
        return "fixed"
    r = float(np.corrcoef(x, y)[0, 1])
    if not np.isfinite(r) or abs(r) < cfg.min_abs_correlation:
        return "uncorrelated"
    return ""


def _standardise(x: Vec) -> Vec:
    s = float(np.std(x))
    return (x - float(np.mean(x))) / (s if s > 0 else 1.0)


def fit_finger(t_s: Vec, angles_deg: FingerAngles, cfg: ContinuationSettings,
               derived_ratio: float) -> ContinuationFit | None:
    """§5 fit of one finger's history ``t (n,)``, ``angles (n, 4)``; None with fewer than ``min_frames``."""
    t = np.asarray(t_s, dtype=float)
    a = np.asarray(angles_deg, dtype=float)
    n = t.shape[0]
    if n < max(cfg.min_frames, 2):
        return None
    deg = min(3, n - 1)
    x, y, side = a[:, PAIR_X], a[:, PAIR_Y], a[:, SIDE]
    reason = correlation_test(x, y, cfg)
    xs, ys = x, y
    if not reason:
        fy, _ = _solve(_vander(_standardise(x), deg), y, cfg.max_condition)  # eq. 2.6: y = f(x)
        gx, _ = _solve(_vander(_standardise(y), deg), x, cfg.max_condition)  # eq. 2.7: x = g(y)
        if fy is None or gx is None:
            reason = "ill-conditioned"
        else:
            ys = _vander(_standardise(x), deg) @ fy
            xs = _vander(_standardise(y), deg) @ gx
    t0 = float(t[0])
    scale = max(float(t[-1] - t0), 1e-6)
    vt = _vander((t - t0) / scale, deg)
    coef, _ = _solve(vt, np.stack([xs, side, ys], axis=1), np.inf)  # eq. 2.8-2.10 (or 2.10-2.12)
    if coef is None or not np.all(np.isfinite(coef)):  # pragma: no cover - distinct times keep vt full rank
        return None
    return ContinuationFit("raw" if reason else "correlation", reason, t0, scale, float(t[-1]), coef,
                           float(derived_ratio), cfg.max_extrapolation_s, t.copy())


_FIT_CACHE: deque[tuple[list[tuple[Vec, FingerAngles]], ContinuationSettings, list[float],
                        list[ContinuationFit | None]]] = deque(maxlen=8)


def _cached_fits(histories: list[tuple[Vec, FingerAngles]], cfg: ContinuationSettings,
                 derived_ratios: list[float]) -> list[ContinuationFit | None] | None:
    """The result of an earlier call with the very same read-only history arrays (what
    :meth:`FingerHistory.arrays` hands out until the history changes), the same settings and ratios."""
    for h, c, r, got in tuple(_FIT_CACHE):  # a snapshot (another thread may append)
        if len(h) == len(histories) and c is cfg and r == derived_ratios and all(
                x[0] is y[0] and x[1] is y[1] for x, y in zip(h, histories, strict=True)):
            return list(got)
    return None


def fit_fingers(histories: list[tuple[Vec, FingerAngles]], cfg: ContinuationSettings,
                derived_ratios: list[float]) -> list[ContinuationFit | None]:
    """:func:`fit_finger` for several fingers at once (same results; batched numpy for the common
    case of at least four frames each, which keeps the per-frame cost down).

    Called again with the same read-only arrays (a hidden finger's unchanged history, frame after frame),
    it returns the fits it computed then (they are immutable) instead of refitting."""
    frozen = all(not t.flags.writeable and not a.flags.writeable for t, a in histories)
    if frozen:
        got = _cached_fits(histories, cfg, derived_ratios)
        if got is not None:
            return got
    out = _fit_fingers(histories, cfg, derived_ratios)
    if frozen:
        _FIT_CACHE.append((list(histories), cfg, list(derived_ratios), list(out)))
    return out


def _fit_fingers(histories: list[tuple[Vec, FingerAngles]], cfg: ContinuationSettings,
                 derived_ratios: list[float]) -> list[ContinuationFit | None]:
    out: list[ContinuationFit | None] = [None] * len(histories)
    batch = [i for i, (t, _) in enumerate(histories) if len(t) >= max(cfg.min_frames, 4)]
    for i, (t, a) in enumerate(histories):
        if i not in batch:
            out[i] = fit_finger(t, a, cfg, derived_ratios[i])
    if not batch:
        return out
    nmax = max(len(histories[i][0]) for i in batch)
    f = len(batch)
    w = np.zeros((f, nmax))
    t = np.zeros((f, nmax))
    a = np.zeros((f, nmax, 4))
    for k, i in enumerate(batch):
        ti, ai = histories[i]
        n = len(ti)
        w[k, :n], t[k, :n], a[k, :n] = 1.0, ti, ai
        t[k, n:] = ti[-1]
        a[k, n:] = ai[-1]
    cnt = w.sum(axis=1, keepdims=True)
    x, y, side = a[..., PAIR_X], a[..., PAIR_Y], a[..., SIDE]
    mx, my = (w * x).sum(1, keepdims=True) / cnt, (w * y).sum(1, keepdims=True) / cnt
    dx, dy = (x - mx) * w, (y - my) * w
    sx = np.sqrt((dx * dx).sum(1, keepdims=True) / cnt)
    sy = np.sqrt((dy * dy).sum(1, keepdims=True) / cnt)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = (dx * dy).sum(1, keepdims=True) / cnt / (sx * sy)
    fixed = (sx[:, 0] < cfg.min_joint_std_deg) | (sy[:, 0] < cfg.min_joint_std_deg)
    uncorr = ~fixed & ~(np.abs(r[:, 0]) >= cfg.min_abs_correlation)
    xs_ = (x - mx) / np.where(sx > 0, sx, 1.0)
    ys_ = (y - my) / np.where(sy > 0, sy, 1.0)
    vx = np.stack([xs_ ** 3, xs_ ** 2, xs_, np.ones_like(xs_)], axis=-1) * w[..., None]  # (f, n, 4)
    vy = np.stack([ys_ ** 3, ys_ ** 2, ys_, np.ones_like(ys_)], axis=-1) * w[..., None]
    mxx = np.einsum("fni,fnj->fij", vx, vx)
    myy = np.einsum("fni,fnj->fij", vy, vy)
    good = ~fixed & ~uncorr
    cond = np.full(f, np.inf)
    ng = int(good.sum())
    if ng:  # one call for both matrices of every finger (the same per-matrix arithmetic)
        c2 = np.linalg.cond(np.concatenate([mxx[good], myy[good]]))
        cond[good] = np.maximum(c2[:ng], c2[ng:])
    illc = good & ~(cond <= cfg.max_condition)
    good &= ~illc
    xr, yr = x.copy(), y.copy()
    ng = int(good.sum())
    if ng:
        rhs2 = np.concatenate([np.einsum("fni,fn->fi", vx[good], y[good]), np.einsum("fni,fn->fi", vy[good], x[good])])
        sol = np.linalg.solve(np.concatenate([mxx[good], myy[good]]), rhs2[..., None])[..., 0]
        fy, gx = sol[:ng], sol[ng:]
        yr[good] = np.einsum("fni,fi->fn", vx[good], fy)  # eq. 2.6 recomputed (weights 0 on padding)
        xr[good] = np.einsum("fni,fi->fn", vy[good], gx)  # eq. 2.7
    t0 = t[:, :1]
    scale = np.maximum(t.max(axis=1, keepdims=True) - t0, 1e-6)
    tau = (t - t0) / scale
    vt = np.stack([tau ** 3, tau ** 2, tau, np.ones_like(tau)], axis=-1) * w[..., None]
    mtt = np.einsum("fni,fnj->fij", vt, vt)
    rhs = np.einsum("fni,fnk->fik", vt, np.stack([xr, side, yr], axis=-1) * w[..., None])
    coef = np.linalg.solve(mtt, rhs)  # (f, 4, 3): eq. 2.8-2.10 (or 2.10-2.12)
    for k, i in enumerate(batch):
        reason = "fixed" if fixed[k] else "uncorrelated" if uncorr[k] else "ill-conditioned" if illc[k] else ""
        ti = histories[i][0]
        out[i] = ContinuationFit("raw" if reason else "correlation", reason, float(ti[0]), float(scale[k, 0]),
                                 float(ti[-1]), coef[k], float(derived_ratios[i]), cfg.max_extrapolation_s,
                                 np.asarray(ti, dtype=float))
    return out
