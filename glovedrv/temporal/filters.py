"""Output smoothing for VR: a One Euro filter per joint (Casiez, Roussel & Vogel, CHI 2012).

The One Euro filter is a first-order low-pass whose cutoff rises with the signal's speed:
``fc = min_cutoff_hz + beta * |dx/dt|`` (dx/dt itself low-passed at ``d_cutoff_hz``). A still hand
gets a low cutoff (little jitter); a fast motion a high one (little lag). It is cheap, needs no model
of the motion, and its two knobs map directly onto the jitter / lag trade-off that
``tools/bench_temporal.py`` measures (docs/temporal.md has the figures). The 20 joints are filtered
as one vectorised array; each joint has its own speed and cutoff.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from glovedrv.profile.models import FilterSettings

Arr = npt.NDArray[np.float64]


def _alpha(cutoff_hz: Arr | float, dt_s: float) -> Arr:
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff_hz, dtype=float))
    return 1.0 / (1.0 + tau / dt_s)


class OneEuroFilter:
    """Filters arrays of a fixed shape (degrees) sampled at increasing times (seconds).

    ``filter(t_s, x)`` returns the smoothed array. A sample whose time is not after the previous
    one returns the previous output unchanged. ``reset()`` forgets the state (next sample passes
    through unfiltered).
    """

    def __init__(self, settings: FilterSettings | None = None, *, min_cutoff_hz: float | None = None,
                 beta: float | None = None, d_cutoff_hz: float | None = None) -> None:
        s = settings or FilterSettings()
        self.min_cutoff_hz = float(min_cutoff_hz if min_cutoff_hz is not None else s.min_cutoff_hz)
        self.beta = float(beta if beta is not None else s.beta)
        self.d_cutoff_hz = float(d_cutoff_hz if d_cutoff_hz is not None else s.d_cutoff_hz)
        if self.min_cutoff_hz <= 0 or self.d_cutoff_hz <= 0 or self.beta < 0:
            raise ValueError("One Euro filter needs min_cutoff_hz > 0, d_cutoff_hz > 0, beta >= 0")
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self._x: Arr | None = None
        self._dx: Arr | None = None

    def filter(self, t_s: float, x: npt.ArrayLike) -> Arr:
        xv = np.asarray(x, dtype=float)
        if self._t is None or self._x is None or self._dx is None or self._x.shape != xv.shape:
            self._t, self._x, self._dx = float(t_s), xv.copy(), np.zeros_like(xv)
            return xv.copy()
        dt = float(t_s) - self._t
        if not dt > 0.0:
            return self._x.copy()
        dx = (xv - self._x) / dt
        a_d = 1.0 / (1.0 + (1.0 / (2.0 * math.pi * self.d_cutoff_hz)) / dt)  # _alpha(d_cutoff_hz, dt), a scalar
        self._dx = self._dx + a_d * (dx - self._dx)
        a = _alpha(self.min_cutoff_hz + self.beta * np.abs(self._dx), dt)
        self._x = self._x + a * (xv - self._x)
        self._t = float(t_s)
        return self._x.copy()
