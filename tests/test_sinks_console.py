from __future__ import annotations

import numpy as np
import pytest

from glovedrv.errors import SinkError
from glovedrv.joints import FINGERS
from glovedrv.sinks.console import ConsoleSink, curl_fraction, render_lines
from glovedrv.types import Estimate, FingerState


def _est(seq=1, curl=0.5, present=True):
    a = np.zeros((5, 4))
    a[1:, 0], a[1:, 2], a[1:, 3] = 90 * curl, 100 * curl, 80 * curl
    a[0, 0], a[0, 2], a[0, 3] = 90 * curl, 60 * curl, 80 * curl
    fs = {f: FingerState(i % 2 == 0, "ik" if i % 2 == 0 else "table", 0.8) for i, f in enumerate(FINGERS)}
    return Estimate(seq=seq, timestamp_ns=seq * 33_000_000, hand="right", angles_deg=a, wrist=None,
                    fingers=fs, hand_present=present)


def test_curl_fraction_spans_zero_to_one():
    assert np.allclose(curl_fraction(_est(curl=0.0).angles_deg), 0)
    assert np.allclose(curl_fraction(_est(curl=1.0).angles_deg), 1)
    assert np.allclose(curl_fraction(_est(curl=0.5).angles_deg), 0.5)


def test_lines_show_every_finger_with_source_and_visibility():
    lines = render_lines(_est(seq=42, present=False))
    assert "seq      42" in lines[0] and "(no hand)" in lines[0]
    assert len(lines) == 6
    assert "thumb" in lines[1] and "seen" in lines[1] and "ik" in lines[1]
    assert "index" in lines[2] and "hidden" in lines[2] and "table" in lines[2]
    assert "#" * 10 + "." * 10 in lines[3]


def test_file_output_and_rate_cap(tmp_path):
    out = tmp_path / "view.txt"
    with ConsoleSink(f"console:{out}?rate=1000000") as s:
        for i in range(3):
            s.send(_est(seq=i))
    text = out.read_text()
    assert text.count("seq ") == 3
    with ConsoleSink(f"console:{out}?rate=0.001") as s:  # one update per 1000 s: only the first shows
        for i in range(5):
            s.send(_est(seq=100 + i))
    assert out.read_text().count("seq ") == 4


def test_bad_rate_and_unwritable_path(tmp_path):
    with pytest.raises(SinkError, match="rate"):
        ConsoleSink("console:?rate=abc")
    s = ConsoleSink(f"console:{tmp_path}/no/such/dir/x.txt")
    with pytest.raises(SinkError, match="cannot open"):
        s.open()
