from __future__ import annotations

import io
import logging
import sys

import numpy as np
import pytest
from cli_helpers import quick_run_argv, run_cli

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
    assert len(lines) == 8
    assert lines[1].split()[:7] == ["finger", "curl", "%", "mp_flex", "mp_abd", "pip", "dip"]
    assert "thumb" in lines[2] and "seen" in lines[2] and "ik" in lines[2]
    assert lines[2].split()[3:7] == ["45.0", "0.0", "30.0", "40.0"]  # the thumb's four angles, degrees
    assert "index" in lines[3] and "hidden" in lines[3] and "table" in lines[3]
    assert "#" * 10 + "." * 10 in lines[4]
    assert "cm_palmar, cm_radial, mp, ip" in lines[-1]


class _Clock:
    """A monotonic clock under the test's control (a real one may read anything, e.g. 5 s after boot)."""

    def __init__(self, now_s: float) -> None:
        self.now_s = now_s

    def __call__(self) -> float:
        return self.now_s


@pytest.mark.parametrize("boot_s", [0.0, 5.0, 1e6])
def test_file_output_and_rate_cap(tmp_path, monkeypatch, boot_s):
    """The first estimate is always drawn, whatever the clock reads (the limiter starts at "never drawn")."""
    clock = _Clock(boot_s)
    monkeypatch.setattr("glovedrv.sinks.console.time.monotonic", clock)
    out = tmp_path / "view.txt"
    with ConsoleSink(f"console:{out}?rate=4") as s:  # at most one update per 0.25 s
        for i in range(3):
            clock.now_s += 0.5
            s.send(_est(seq=i))
    text = out.read_text()
    assert text.count("seq ") == 3
    with ConsoleSink(f"console:{out}?rate=0.001") as s:  # one update per 1000 s: only the first shows
        for i in range(5):
            clock.now_s += 1.0
            s.send(_est(seq=100 + i))
    assert out.read_text().count("seq ") == 4


def test_bad_rate_and_unwritable_path(tmp_path):
    with pytest.raises(SinkError, match="rate"):
        ConsoleSink("console:?rate=abc")
    with pytest.raises(SinkError, match="does not exist"):  # refused at start, before anything streams
        ConsoleSink(f"console:{tmp_path}/no/such/dir/x.txt")
    s = ConsoleSink(f"console:{tmp_path}/")  # a folder, not a file
    with pytest.raises(SinkError, match="cannot open"):
        s.open()


def test_time_is_since_the_first_estimate_not_since_boot(tmp_path):
    out = tmp_path / "view.txt"
    with ConsoleSink(f"console:{out}?rate=1000000") as s:
        for i, t_ns in enumerate((5_000_000_000_000, 5_000_500_000_000)):  # ~83 min after boot
            e = _est(seq=i)
            s.send(Estimate(**{**e.__dict__, "timestamp_ns": t_ns}))
    heads = [ln for ln in out.read_text().splitlines() if ln.startswith("glovedrv")]
    assert [h.split(" t ")[1].split(" s")[0].strip() for h in heads] == ["0.000", "0.500"]


def test_console_without_colon_is_stdout_not_a_file(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with ConsoleSink("console") as s:
        s.send(_est(seq=7))
    assert "seq       7" in capsys.readouterr().out
    assert not (tmp_path / "console").exists()


class _Tty(io.StringIO):
    """One terminal for stdout and stderr alike: what both write, in order."""

    def isatty(self):
        return True


def test_tty_redraws_in_place_and_log_lines_go_above_the_block(monkeypatch):
    term = _Tty()
    monkeypatch.setattr(sys, "stdout", term)
    handler = logging.StreamHandler(term)
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        with ConsoleSink("console:?rate=1000000") as s:
            s.send(_est(seq=1))
            first = term.getvalue()
            s.send(_est(seq=2))
            second = term.getvalue()[len(first):]
            logging.getLogger("glovedrv.test").warning("a log line")
            third = term.getvalue()[len(first) + len(second):]
        assert handler.stream is term  # restored on close
    finally:
        root.removeHandler(handler)
    n = len(render_lines(_est()))
    assert not first.startswith("\x1b") and first.count("\n") == n  # first block: no cursor movement
    assert second.startswith(f"\x1b[{n}F") and "seq       2" in second  # cursor up over the block, redraw
    # the log line: block erased, line printed, block drawn again below it (still seq 2)
    assert third.startswith(f"\x1b[{n}F\x1b[J") and "a log line\n" in third
    assert third.index("a log line") < third.index("seq       2")


def test_piped_output_has_no_control_codes(tmp_path):
    res = run_cli(quick_run_argv(sink="console:?rate=1000", frames=4))
    assert res.returncode == 0, res.stderr
    assert "\x1b" not in res.stdout
    lines = res.stdout.splitlines()
    assert sum(ln.startswith("glovedrv  right hand  t ") for ln in lines) >= 1
    assert lines[1].startswith("finger  curl")
