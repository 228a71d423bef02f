"""Hostile input: every bad value refused at the door with one short line (exit 2), never streamed.

Profiles with non-finite or absurd numbers, unbounded files (``/dev/zero``, FIFOs), image headers
claiming huge sizes, sink addresses that can never work, and 100 KB inputs quoted in messages.
"""

from __future__ import annotations

from glovedrv.cli import main as cli
from glovedrv.errors import MAX_MESSAGE_CHARS, GlovedrvError, SinkError

LONG = "A" * 100_000


def _one_line_exit_2(capsys, argv: list[str]) -> str:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err[:2000]
    return err


# ---------------------------------------------------------------- long inputs in messages


def test_a_100_kb_sink_url_is_cut_in_the_message_keeping_its_head_and_the_problem(capsys):
    err = _one_line_exit_2(capsys, ["run", "--no-control", "--sink", f"udp://127.0.0.1:9?{LONG}=1"])
    assert len(err) < MAX_MESSAGE_CHARS + 40, len(err)
    assert "--sink 'udp://127.0.0.1:9?AAA" in err and "unknown option" in err and "(allowed: format)" in err
    err = _one_line_exit_2(capsys, ["run", "--no-control", "--sink", f"{LONG}:x"])  # unknown scheme
    assert len(err) < MAX_MESSAGE_CHARS + 40 and "unknown sink scheme" in err, err


def test_every_domain_error_is_clipped_whatever_builds_it():
    for e in (SinkError(f"--sink {LONG!r}: bad"), GlovedrvError(LONG)):
        text = str(e)
        assert len(text) <= MAX_MESSAGE_CHARS and text.startswith(str(e.args[0])[:20])
    assert str(SinkError("short")) == "short"
