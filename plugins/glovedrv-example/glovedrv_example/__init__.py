"""Example glovedrv plugin: a CSV sink registered through the ``glovedrv`` entry-point group.

Everything a plugin needs is here: ``@hookimpl`` functions named after the hook
specs in ``glovedrv.hookspecs``; a factory that builds the component from the
``--sink`` URL and the ComponentContext; a component with open/send/close.
"""

from __future__ import annotations

import csv
import logging
import sys
from typing import IO, Any

from glovedrv.errors import SinkError
from glovedrv.hookspecs import ComponentContext, Register, hookimpl
from glovedrv.joints import FLAT_NAMES

__version__ = "0.1.0"
log = logging.getLogger(__name__)


class CsvSink:
    """``csv:PATH``: one row per estimate (``csv:-`` = standard output)."""

    def __init__(self, url: str) -> None:
        scheme, _, path = url.partition(":")
        if scheme != "csv" or not path:
            raise SinkError(f"--sink {url!r}: expected csv:PATH (or csv:- for standard output)")
        self.name = url
        self.path = path
        self._fh: IO[str] | None = None
        self._writer: Any = None
        self.rows = 0

    def open(self) -> None:
        if self._fh is not None:
            return
        try:
            self._fh = sys.stdout if self.path == "-" else open(self.path, "w", newline="", encoding="utf-8")
        except OSError as e:
            raise SinkError(f"{self.name}: cannot open {self.path} ({e.strerror})") from None
        self._writer = csv.writer(self._fh)
        self._writer.writerow(["seq", "t", "hand", "hand_present", *FLAT_NAMES])

    def send(self, estimate: Any) -> None:
        if self._writer is None:
            raise SinkError(f"{self.name}: send() before open()")
        angles = [f"{v:.3f}" for v in estimate.angles_deg.reshape(-1)]
        self._writer.writerow([estimate.seq, f"{estimate.t:.6f}", estimate.hand, int(estimate.hand_present),
                               *angles])
        self.rows += 1

    def close(self) -> None:
        if self._fh is not None:
            self._fh.flush()
            if self._fh is not sys.stdout:
                self._fh.close()
            self._fh = None
            self._writer = None


def make_csv_sink(url: str, ctx: ComponentContext) -> CsvSink:
    return CsvSink(url)


@hookimpl
def glovedrv_register_sinks(register: Register) -> None:
    register("csv", make_csv_sink)


@hookimpl
def glovedrv_profile_loaded(ctx: ComponentContext, reason: str) -> None:
    log.info("example_csv: profile %s active (%s)", ctx.hand.name, reason)
