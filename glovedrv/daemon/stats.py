"""Rolling timing windows and rate meters for the daemon's live statistics."""

from __future__ import annotations

import re
import threading
import time
from collections import Counter, deque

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


ONE_SHOT_THREADS = ("glovedrv-control-conn", "glovedrv-posture-model", "glovedrv-posture-trees", "glovedrv-warm-up")
"""Threads that end when their job does (a control request, a model load, tree builds, the warm-up): alive or
not at a given moment depending on timing, so a leak check counts them apart from the long-lived ones."""

_SUFFIX = re.compile(r"-\d+( \(.*\))?$")


def thread_census() -> dict[str, object]:
    """This process's Python threads: ``{"total": n, "long_lived": n, "by_name": {name: count}}`` (a default
    name's ``-N`` suffix dropped), ``long_lived`` leaving out :data:`ONE_SHOT_THREADS`."""
    names = Counter(_SUFFIX.sub("", t.name) for t in threading.enumerate())
    total = sum(names.values())
    one_shot = sum(names[n] for n in ONE_SHOT_THREADS)
    return {"total": total, "long_lived": total - one_shot, "by_name": dict(sorted(names.items()))}
