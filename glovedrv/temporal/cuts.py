"""Cut detection: frames that cannot follow each other, so the temporal state must not carry over.

The temporal strategies (continuation, shadow space), the visible-finger IK's choice between two
solutions and the output filter all assume each frame continues the previous one. That is false
after a jump: frames of unrelated poses in one folder (``glovedrv estimate DIR``), a video cut, a
camera switch, a hand that left and came back. Smoothing across such a jump drags the new pose
toward the old one (measured: 120 unrelated held-out poses, all-joint MAE 7.2 deg unfiltered, 10.4
with the One Euro filter carried across them).

A **cut** is declared when, between two frames with the back-of-hand marker, any of these moves
faster than a purposeful hand motion does (rates per second, so they hold at any frame rate):

====================  =========  ==============================================================
change                default    why this value
====================  =========  ==============================================================
marker position       600 mm/s   fast reaching peaks near 1 m/s but seldom lasts; 20 mm a frame
                                 at 30 fps. Over the 57 rendered benchmark sequences (5,694 frame
                                 pairs) the largest was 8.7 mm a frame, p99 3.3 mm.
marker rotation       360 deg/s  12 deg a frame at 30 fps; sequences: p99 4.2 deg, max 27 (a
                                 marker-pose flip, where a fresh start is right too).
silhouette log-area   4.5 /s     a 16 % change of the normalised area in one frame at 30 fps;
                                 sequences: p99 0.047, max 0.17 (per frame).
visible tip           1.4 image  a tip seen in both frames crossing 30 px of a 640 px image in one
                      widths/s   frame; sequences: p99 10 px, max 28 px.
gap                   0.5 s      more time between frames than the continuation trusts history.
====================  =========  ==============================================================

On 119 pairs of unrelated held-out poses every pair was a cut; over the sequences 4 of 5,694
pairs were (0.07 %). A false cut in a very fast real motion costs little: the filter restarts
from the current estimate (no lag for one frame) and hidden fingers use the per-frame strategies
until the history refills. The thresholds are pipeline settings (``cuts``, docs/temporal.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from glovedrv.errors import UsageError
from glovedrv.types import Features


@dataclass(frozen=True)
class CutSettings:
    enabled: bool = True
    position_mm_s: float = 600.0
    rotation_deg_s: float = 360.0
    log_area_per_s: float = 4.5
    tip_widths_per_s: float = 1.4
    max_gap_s: float = 0.5

    @classmethod
    def from_value(cls, value: Any) -> CutSettings:
        """``None`` -> defaults; ``False`` -> disabled; a mapping of the fields above."""
        if value is None or value is True:
            return cls()
        if value is False:
            return cls(enabled=False)
        if isinstance(value, CutSettings):
            return value
        if not isinstance(value, dict):
            raise UsageError(f"setting 'cuts' must be true, false or a mapping, got {type(value).__name__}")
        known = {f.name for f in fields(cls)}
        bad = sorted(set(value) - known)
        if bad:
            raise UsageError(f"setting cuts.{bad[0]} is unknown (known: {', '.join(sorted(known))})")
        out = cls(**value)
        for f in fields(cls):
            v = getattr(out, f.name)
            if f.name != "enabled" and not (isinstance(v, int | float) and v > 0):
                raise UsageError(f"setting cuts.{f.name} must be a positive number, got {v!r}")
        return out


def _angle_between_deg(r1: np.ndarray, r2: np.ndarray) -> float:
    c = (float(np.trace(np.asarray(r1).T @ np.asarray(r2))) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


class CutDetector:
    """``check(features) -> reason | None``: the reason the frame cannot follow the last one with a hand."""

    def __init__(self, settings: CutSettings | None = None) -> None:
        self.settings = settings or CutSettings()
        self._last: Features | None = None

    def reset(self) -> None:
        self._last = None

    def check(self, f: Features) -> str | None:
        s = self.settings
        if not s.enabled or f.marker is None:
            return None
        last, self._last = self._last, f
        if last is None or last.marker is None:
            return None
        dt = (f.timestamp_ns - last.timestamp_ns) / 1e9
        if not dt > 0:
            return "time went backwards" if dt < 0 else None
        if dt > s.max_gap_s:
            return f"{dt:.2f} s gap"
        dpos = float(np.linalg.norm(np.asarray(f.marker.position_mm) - np.asarray(last.marker.position_mm)))
        if dpos / dt > s.position_mm_s:
            return f"marker moved {dpos:.0f} mm"
        drot = _angle_between_deg(last.marker.rotation, f.marker.rotation)
        if drot / dt > s.rotation_deg_s:
            return f"marker turned {drot:.0f} deg"
        a, b = last.silhouette, f.silhouette
        if a is not None and b is not None and a.area_mm2 > 0 and b.area_mm2 > 0:
            dla = abs(math.log(b.area_mm2 / a.area_mm2))
            if dla / dt > s.log_area_per_s:
                return f"silhouette area changed {100 * (math.exp(dla) - 1):.0f} %"
        both = np.asarray(f.tip_visible, dtype=bool) & np.asarray(last.tip_visible, dtype=bool)
        if both.any():
            d = float(np.max(np.linalg.norm(np.asarray(f.tips_px)[both] - np.asarray(last.tips_px)[both], axis=1)))
            width = float(f.image_size[0]) or 1.0
            if d / width / dt > s.tip_widths_per_s:
                return f"a fingertip jumped {d:.0f} px"
        return None
