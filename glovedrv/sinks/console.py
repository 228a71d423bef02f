"""A sink that shows the stream in a terminal: per finger a curl bar, the joint angles, source, confidence.

``--sink console:`` or ``--sink console`` (stdout) or ``console:PATH`` (append to a file), at up
to ``?rate=HZ`` updates a second (default 10). On a terminal the block (a status line with the
time since the first estimate, a header naming the joints, a row per finger) redraws in place and
log lines print above it (:class:`glovedrv.terminal.LiveBlock`); piped or to a file it is plain
text, one block after the other. It is the consumer the README's quick start shows.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import time
from collections.abc import Mapping
from typing import IO
from urllib.parse import parse_qs

import numpy as np
import numpy.typing as npt

from glovedrv.errors import SinkError
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.joints import FINGER_JOINTS, FINGERS, THUMB_JOINTS
from glovedrv.sinks import check_folder
from glovedrv.terminal import LiveBlock
from glovedrv.types import Estimate, FingerState

log = logging.getLogger(__name__)

BAR = 20


def curl_fraction(angles_deg: np.ndarray) -> np.ndarray:
    """(5,) 0..1 per finger: thumb (mp + ip + cm_palmar) / 230, fingers (mp + pip + dip) / 270."""
    a = np.asarray(angles_deg, dtype=float)
    thumb = (a[0, 0] + a[0, 2] + a[0, 3]) / 230.0
    fingers = (a[1:, 0] + a[1:, 2] + a[1:, 3]) / 270.0
    return np.clip(np.concatenate([[thumb], fingers]), 0.0, 1.0)


JOINT_HEADER = " ".join(f"{j:>7}" for j in FINGER_JOINTS)
THUMB_NOTE = "thumb's joints: " + ", ".join(THUMB_JOINTS)


def block_lines(head: str, angles_deg: npt.ArrayLike, fingers: Mapping[str, FingerState]) -> list[str]:
    """The view of one hand: ``head``, a header naming the columns, one row per finger (curl bar and
    percent, the four joint angles in degrees, whether the tip marker is seen, source, confidence),
    and the thumb's joint names. Shared by the console sink and ``glovedrv listen``."""
    a = np.asarray(angles_deg, dtype=float)
    lines = [head, f"{'finger':<7} {'curl':<{BAR + 2}} {'%':>5}  {JOINT_HEADER}  {'tip':<6} {'source':<13} conf"]
    curls = curl_fraction(a)
    for i, f in enumerate(FINGERS):
        st = fingers[f]
        n = int(round(curls[i] * BAR))
        eye = "seen" if st.visible else "hidden"
        joints = " ".join(f"{v:7.1f}" for v in a[i])
        lines.append(f"{f:<7} [{'#' * n}{'.' * (BAR - n)}] {curls[i] * 100:5.1f}  {joints}  {eye:<6} "
                     f"{st.source:<13} {st.confidence:4.2f}")
    lines.append(f"(angles in degrees; {THUMB_NOTE})")
    return lines


def render_lines(est: Estimate, fps: float | None = None, t0_ns: int | None = None) -> list[str]:
    """The text block for one estimate (no terminal control codes); time since ``t0_ns``
    (by default the estimate's own clock)."""
    t_s = (est.timestamp_ns - t0_ns) / 1e9 if t0_ns is not None else est.t
    head = f"glovedrv  {est.hand} hand  t {t_s:9.3f} s  seq {est.seq:7d}"
    if fps is not None:
        head += f"  {fps:5.1f} fps"
    head += "  hand present" if est.hand_present else "  (no hand)"
    return block_lines(head, est.angles_deg, est.fingers)


class ConsoleSink:
    """``console:`` / ``console`` (stdout) or ``console:PATH`` (appended to a file)."""

    def __init__(self, url: str) -> None:
        self.name = "console"
        _, _, rest = url.partition(":")  # "console" alone is stdout too, not a file named "console"
        path, _, query = rest.partition("?")
        self._path = path
        q = parse_qs(query)
        try:
            rate = float(q.get("rate", ["10"])[0])
            if not rate > 0 or rate == float("inf"):
                raise ValueError
            self._min_interval = 1.0 / rate
        except (ValueError, ZeroDivisionError):
            raise SinkError(f"{url}: rate must be a positive number of updates per second") from None
        if self._path:
            check_folder(url, self._path)
        self._out: IO[str] | None = None
        self._own = False
        self._last: float | None = None  # when the view was last drawn (None: never)
        self._t0_ns: int | None = None  # the first estimate's time: the view shows time since start
        self._times: list[float] = []
        self._block: LiveBlock | None = None
        self._logs: contextlib.ExitStack | None = None

    def open(self) -> None:
        if self._path:
            try:
                self._out = open(self._path, "a", encoding="utf-8")  # noqa: SIM115 - closed in close()
            except OSError as e:
                raise SinkError(f"console:{self._path}: cannot open for writing ({e.strerror})") from None
            self._own = True
            self._block = LiveBlock(self._out, tty=False)
        else:
            self._out = sys.stdout
            self._block = LiveBlock(self._out)
        self._logs = contextlib.ExitStack()
        self._logs.enter_context(self._block.hold_logs())

    def send(self, estimate: Estimate) -> None:
        if self._out is None or self._block is None:
            raise SinkError("console sink used before open()")
        if self._t0_ns is None:
            self._t0_ns = estimate.timestamp_ns
        now = time.monotonic()
        self._times.append(now)
        self._times = self._times[-30:]
        if self._last is not None and now - self._last < self._min_interval:
            return
        self._last = now
        fps = (len(self._times) - 1) / (self._times[-1] - self._times[0]) if len(self._times) > 1 and \
            self._times[-1] > self._times[0] else None
        self._block.show(render_lines(estimate, fps, self._t0_ns))

    def close(self) -> None:
        if self._logs is not None:
            self._logs.close()
            self._logs = None
        if self._block is not None:
            self._block.close()
        if self._own and self._out is not None:
            self._out.close()
        self._out = None

    def __enter__(self) -> ConsoleSink:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_console_sink(url: str, ctx: object = None) -> ConsoleSink:
    """SinkFactory for ``--sink console:`` (the profile does not matter to the terminal view)."""
    return ConsoleSink(url)


@hookimpl
def glovedrv_register_sinks(register: Register) -> None:
    """Built-in plugin: the terminal view, ``--sink console:``."""
    register("console", make_console_sink)
