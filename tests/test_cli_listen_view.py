"""`glovedrv listen` on a terminal: the labelled table, redrawn in place (piped: plain lines, elsewhere)."""

from __future__ import annotations

import io

import numpy as np

from glovedrv.cli.listen_view import ListenView, table_lines
from glovedrv.joints import FINGERS
from glovedrv.types import Estimate, FingerState


class _Tty(io.StringIO):
    def isatty(self):
        return True


class _Clock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def _d(seq: int) -> dict:
    a = np.arange(20, dtype=float).reshape(5, 4)
    fs = {f: FingerState(i != 1, "ik", 0.5) for i, f in enumerate(FINGERS)}
    return Estimate(seq=seq, timestamp_ns=0, hand="left", angles_deg=a, wrist=None, fingers=fs).to_json_dict()


class _E:
    def __init__(self, d: dict) -> None:
        self._d = d

    def to_json_dict(self) -> dict:
        return self._d


def test_table_names_the_columns_and_shows_each_joint():
    lines = table_lines(_d(5), 1.5, "received 1")
    assert "seq       5" in lines[0] and "left hand" in lines[0] and "1.50 ms" in lines[0]
    assert lines[1].split()[3:7] == ["mp_flex", "mp_abd", "pip", "dip"]
    assert lines[3].split()[0] == "index" and lines[3].split()[3:8] == ["4.0", "5.0", "6.0", "7.0", "hidden"]
    assert lines[-1] == "received 1"


def test_view_redraws_in_place_at_a_bounded_rate():
    term, clock = _Tty(), _Clock()
    view = ListenView(term, clock=clock)
    assert view.tty
    view.update(_d(1), None, lambda: "s1")
    n = term.getvalue().count("\n")
    view.update(_d(2), None, lambda: "s2")  # same instant: not drawn
    assert "seq       2" not in term.getvalue()
    clock.now_s += 1.0
    view.update(_E(_d(3)), None, lambda: "s3")  # a decoded datagram object works too
    view.close()
    tail = term.getvalue().split("s1", 1)[1]
    assert f"\x1b[{n}F" in tail and "seq       3" in tail  # cursor back up over the block, then the new one
