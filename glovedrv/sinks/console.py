"""A sink that shows the stream in a terminal: per finger a curl bar, its source and confidence.

``--sink console:`` (stdout) or ``console:PATH`` (append to a file). On a
terminal it redraws in place at up to ``?rate=HZ`` (default 10); elsewhere it
writes one line per update. It is the consumer the README's quick start shows.
"""

from __future__ import annotations

import logging
import sys
import time
from typing import IO
from urllib.parse import parse_qs, urlsplit

import numpy as np

from glovedrv.errors import SinkError
from glovedrv.joints import FINGERS
from glovedrv.types import Estimate

log = logging.getLogger(__name__)

BAR = 20


def curl_fraction(angles_deg: np.ndarray) -> np.ndarray:
    """(5,) 0..1 per finger: thumb (mp + ip + cm_palmar) / 230, fingers (mp + pip + dip) / 270."""
    a = np.asarray(angles_deg, dtype=float)
    thumb = (a[0, 0] + a[0, 2] + a[0, 3]) / 230.0
    fingers = (a[1:, 0] + a[1:, 2] + a[1:, 3]) / 270.0
    return np.clip(np.concatenate([[thumb], fingers]), 0.0, 1.0)


def render_lines(est: Estimate, fps: float | None = None) -> list[str]:
    """The text block for one estimate (no terminal control codes)."""
    head = f"seq {est.seq:7d}  t {est.t:9.3f} s  {est.hand} hand"
    if fps is not None:
        head += f"  {fps:5.1f} fps"
    if not est.hand_present:
        head += "  (no hand)"
    lines = [head]
    curls = curl_fraction(est.angles_deg)
    for i, f in enumerate(FINGERS):
        st = est.fingers[f]
        n = int(round(curls[i] * BAR))
        eye = "seen  " if st.visible else "hidden"
        lines.append(f"  {f:<6} [{'#' * n}{'.' * (BAR - n)}] {curls[i] * 100:5.1f}%  {eye} "
                     f"{st.source:<13} conf {st.confidence:4.2f}")
    return lines


class ConsoleSink:
    def __init__(self, url: str) -> None:
        parts = urlsplit(url)
        self.name = "console"
        self._path = parts.path or (url.split(":", 1)[1].split("?", 1)[0] if ":" in url else "")
        q = parse_qs(parts.query)
        try:
            self._min_interval = 1.0 / float(q.get("rate", ["10"])[0])
        except (ValueError, ZeroDivisionError):
            raise SinkError(f"{url}: rate must be a positive number of updates per second") from None
        self._out: IO[str] | None = None
        self._own = False
        self._last = 0.0
        self._drawn = 0
        self._times: list[float] = []

    def open(self) -> None:
        if self._path:
            try:
                self._out = open(self._path, "a", encoding="utf-8")  # noqa: SIM115 - closed in close()
            except OSError as e:
                raise SinkError(f"console:{self._path}: cannot open for writing ({e.strerror})") from None
            self._own = True
        else:
            self._out = sys.stdout

    def send(self, estimate: Estimate) -> None:
        if self._out is None:
            raise SinkError("console sink used before open()")
        now = time.monotonic()
        self._times.append(now)
        self._times = self._times[-30:]
        if now - self._last < self._min_interval:
            return
        self._last = now
        fps = (len(self._times) - 1) / (self._times[-1] - self._times[0]) if len(self._times) > 1 and \
            self._times[-1] > self._times[0] else None
        lines = render_lines(estimate, fps)
        tty = not self._own and self._out.isatty()
        if tty and self._drawn:
            self._out.write(f"\x1b[{self._drawn}F")  # cursor up to redraw in place
        self._out.write("\n".join(line + ("\x1b[K" if tty else "") for line in lines) + "\n")
        self._out.flush()
        self._drawn = len(lines)

    def close(self) -> None:
        if self._own and self._out is not None:
            self._out.close()
        self._out = None

    def __enter__(self) -> ConsoleSink:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
