"""Rolling timing windows and rate meters for the daemon's live statistics."""

from __future__ import annotations

import threading
import time
from collections import deque

import numpy as np


class Window:
    """The last ``size`` samples of one quantity (e.g. milliseconds); thread-safe appends."""

    def __init__(self, size: int = 600) -> None:
        self._d: deque[float] = deque(maxlen=size)
        self._lock = threading.Lock()
        self.count = 0  # samples ever added

    def add(self, value: float) -> None:
        with self._lock:
            self._d.append(float(value))
            self.count += 1

    def values(self) -> np.ndarray:
        with self._lock:
            return np.fromiter(self._d, dtype=float, count=len(self._d))

    def summary(self, ndigits: int = 3) -> dict[str, float] | None:
        """``{"p50", "p99", "mean", "max", "n"}`` over the window, or None when empty."""
        v = self.values()
        if v.size == 0:
            return None
        p50, p99 = np.percentile(v, [50, 99])
        return {"p50": round(float(p50), ndigits), "p99": round(float(p99), ndigits),
                "mean": round(float(v.mean()), ndigits), "max": round(float(v.max()), ndigits), "n": int(v.size)}


class RateMeter:
    """Events per second over the last ``horizon_s`` seconds."""

    def __init__(self, horizon_s: float = 2.0) -> None:
        self._t: deque[int] = deque()
        self._horizon_ns = int(horizon_s * 1e9)
        self._lock = threading.Lock()

    def tick(self, t_ns: int | None = None) -> None:
        t = time.monotonic_ns() if t_ns is None else t_ns
        with self._lock:
            self._t.append(t)
            self._trim(t)

    def _trim(self, now: int) -> None:
        while self._t and now - self._t[0] > self._horizon_ns:
            self._t.popleft()

    def rate(self, now_ns: int | None = None) -> float:
        now = time.monotonic_ns() if now_ns is None else now_ns
        with self._lock:
            self._trim(now)
            n = len(self._t)
            if n < 2:
                return 0.0
            span = (self._t[-1] - self._t[0]) / 1e9
            return (n - 1) / span if span > 0 else 0.0
