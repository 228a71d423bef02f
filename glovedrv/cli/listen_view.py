"""``glovedrv listen`` on a terminal: a labelled table of the newest estimate, redrawn in place.

Piped or with ``--json`` / ``--quiet``, ``listen`` prints plain lines instead (cmd_listen.py).
The table is the console sink's (:func:`glovedrv.sinks.console.block_lines`) under a status line
(sequence, hand, latency) and the running loss / latency summary.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import IO, Any

from glovedrv.joints import FINGERS, angles_from_mapping
from glovedrv.sinks.console import block_lines
from glovedrv.terminal import LiveBlock
from glovedrv.types import FingerState

REDRAW_HZ = 15.0


def table_lines(d: dict[str, Any], latency_ms: float | None, summary: str) -> list[str]:
    """The view of one received estimate dict (the estimate JSON) and the stream's summary line."""
    lat = f"{latency_ms:6.2f} ms" if latency_ms is not None else "n/a"
    present = "hand present" if d.get("hand_present", True) else "(no hand)"
    head = f"glovedrv listen  {d['hand']} hand  seq {int(d['seq']):7d}  latency {lat}  {present}"
    fingers = {f: FingerState(bool(st["visible"]), str(st.get("source", "?")), float(st.get("confidence", 0.0)))
               for f, st in ((f, d["fingers"][f]) for f in FINGERS)}
    return [*block_lines(head, angles_from_mapping(d["angles_deg"], fill=0.0), fingers), summary]


class ListenView:
    """Redraws :func:`table_lines` in place at up to :data:`REDRAW_HZ` (only on a terminal: check ``tty``)."""

    def __init__(self, out: IO[str], clock: Callable[[], float] = time.monotonic) -> None:
        self.block = LiveBlock(out)
        self.tty = self.block.tty
        self._clock = clock
        self._last: float | None = None
        self._logs = self.block.hold_logs()
        self._logs.__enter__()

    def update(self, d: Any, latency_ms: float | None, summary: Callable[[], str]) -> None:
        """Show ``d`` (the estimate JSON dict, or anything with ``to_json_dict()``) unless drawn too recently."""
        now = self._clock()
        if self._last is not None and now - self._last < 1.0 / REDRAW_HZ:
            return
        self._last = now
        js = d.to_json_dict() if hasattr(d, "to_json_dict") else d
        self.block.show(table_lines(js, latency_ms, summary()))

    def close(self) -> None:
        self._logs.__exit__(None, None, None)
        self.block.close()
