"""The OpenGloves sink on a pty (serial stand-in), a pty it creates, files, FIFOs and (not) Windows pipes."""

from __future__ import annotations

import os
import select
import struct
import sys
import termios
import time

import numpy as np
import pytest

from glovedrv.errors import SinkError
from glovedrv.hookspecs import ComponentContext
from glovedrv.joints import FINGERS
from glovedrv.sinks.opengloves import PIPE_V2, decode_alpha, make_og_sink, unpack_pipe_v2
from glovedrv.types import Estimate, FingerState


def estimate(frac: float, hand_prof=None, seq: int = 0) -> Estimate:
    from glovedrv.sinks.opengloves import limit_arrays

    lo, hi = limit_arrays(hand_prof.limits_deg if hand_prof is not None else None)
    a = lo + frac * (hi - lo)
    a[1:, 1] = 0.0
    return Estimate(seq=seq, timestamp_ns=seq, hand="right", angles_deg=a, wrist=None,
                    fingers={f: FingerState(True, "ik", 1.0) for f in FINGERS})


def read_lines(fd: int, n: int, timeout_s: float = 30.0, until=None) -> list[str]:
    """Lines read from ``fd`` until ``n`` have arrived (or, with ``until``, until ``until(bytes so far)``);
    ``timeout_s`` only bounds a failure."""
    buf = b""
    end = time.monotonic() + timeout_s
    done = until or (lambda b: b.count(b"\n") >= n)
    while not done(buf) and time.monotonic() < end:
        r, _, _ = select.select([fd], [], [], 0.05)
        if r:
            buf += os.read(fd, 65536)
    return buf.decode("ascii").splitlines(keepends=True)


def _ends_with_curl_1(buf: bytes) -> bool:
    """Whether the last complete line read is the fully curled hand's."""
    lines = buf.decode("ascii", "replace").splitlines()
    return buf.endswith(b"\n") and bool(lines) and decode_alpha(lines[-1]).get("curl") == [1.0] * 5


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    yield master, os.ttyname(slave)
    os.close(master)
    os.close(slave)


def test_lines_on_a_serial_pty_parse_back(pty_pair):
    master, name = pty_pair
    with make_og_sink(f"opengloves:{name}?rate=0", None) as sink:
        for k, frac in enumerate((0.0, 0.5, 1.0)):
            sink.send(estimate(frac, seq=k))
        attrs = termios.tcgetattr(sink._writer.fd)
        assert attrs[4] == termios.B115200 and not attrs[1] & termios.OPOST  # raw: no "\n" -> "\r\n"
        lines = read_lines(master, 3)
    assert len(lines) == 3 and all(ln.endswith("\n") and "\r" not in ln for ln in lines)
    curls = [decode_alpha(ln)["curl"] for ln in lines]
    assert curls[0] == [0.0] * 5 and curls[2] == [1.0] * 5
    assert curls[1] == pytest.approx([0.5] * 5, abs=1 / 4095)
    assert decode_alpha(lines[2])["buttons"] == ["I", "L", "M"]


def test_profile_ranges_come_from_the_context(hand, camera, pty_pair):
    master, name = pty_pair
    lim = hand.limits_deg.model_copy(update={"index": hand.limits_deg.index.model_copy(update={"pip": [0.0, 50.0]})})
    narrow = hand.model_copy(update={"limits_deg": lim})
    sink = make_og_sink(f"opengloves:{name}?rate=0", ComponentContext(hand=narrow, camera=camera))
    with sink:
        est = estimate(0.0)
        est.angles_deg[1, 2] = 25.0  # half of the narrowed PIP range
        sink.send(est)
        (line,) = read_lines(master, 1)
    assert decode_alpha(line)["joints"][1][2] == pytest.approx(0.5, abs=1 / 4095)


def test_rate_cap_and_baud_cap(tmp_path, pty_pair):
    path = tmp_path / "og.txt"
    with make_og_sink(f"opengloves:{path}?rate=1", None) as sink:
        for k in range(10):
            sink.send(estimate(0.3, seq=k))
    assert sink.sent == 1 and sink.skipped == 9
    assert len(path.read_text().splitlines()) == 1
    master, name = pty_pair
    with make_og_sink(f"opengloves:{name}?rate=0&baud=9600", None) as slow:
        slow.send(estimate(0.3))
        slow.send(estimate(0.3))  # ~200 chars at 9600 baud need ~0.26 s: the second is skipped
    assert slow.sent == 1 and slow.skipped == 1


def _unread_bytes(fd: int) -> int:
    import fcntl
    import termios

    return struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]


def _wait_until_settled(fd: int, timeout_s: float = 5.0) -> None:
    """Until two reads of the pty's unread count, 20 ms apart, agree (or the timeout)."""
    end = time.monotonic() + timeout_s
    last = _unread_bytes(fd)
    while time.monotonic() < end:
        time.sleep(0.02)
        now = _unread_bytes(fd)
        if now == last:
            return
        last = now


def test_created_pty_link_serves_a_late_reader(tmp_path):
    link = tmp_path / "og-right"
    with make_og_sink(f"opengloves:pty:{link}?rate=0", None) as sink:
        assert os.path.islink(link)
        for k in range(3000):  # nobody reads: must neither block nor fail
            sink.send(estimate(0.2, seq=k))
        # the line discipline takes written bytes in asynchronously (later under load): wait until the
        # unread count it reports has settled, then one more line lets the writer see the whole backlog
        _wait_until_settled(sink._writer.slave)
        sink.send(estimate(0.2))
        rfd = os.open(link, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
        try:
            sink.send(estimate(1.0))
            lines = read_lines(rfd, 4, until=_ends_with_curl_1)  # the newest line came last
        finally:
            os.close(rfd)
    assert 1 <= len(lines) <= 3, lines  # the whole window: up to STALE_LINES old lines + the new one, no backlog
    assert decode_alpha(lines[-1])["curl"] == [1.0] * 5
    assert not os.path.lexists(link)  # removed on close


def test_pipe_v2_records_to_a_file(tmp_path):
    path = tmp_path / "pipe.bin"
    with make_og_sink(f"opengloves:{path}?format=pipe_v2&rate=0", None) as sink:
        sink.send(estimate(0.0))
        sink.send(estimate(1.0))
    data = path.read_bytes()
    assert len(data) == 2 * PIPE_V2.size
    first, second = unpack_pipe_v2(data[:120]), unpack_pipe_v2(data[120:])
    assert np.all(first["flexion"] == 0.0) and np.all(second["flexion"] == 1.0)
    assert second["grab"] and second["pinch"] and second["trigger_value"] == 1.0


def test_fifo_without_reader_does_not_block(tmp_path):
    fifo = tmp_path / "og.fifo"
    os.mkfifo(fifo)
    with make_og_sink(f"opengloves:{fifo}?rate=0", None) as sink:
        t0 = time.monotonic()
        for k in range(50):
            sink.send(estimate(0.5, seq=k))
        assert time.monotonic() - t0 < 1.0 and sink.dropped == 50


@pytest.mark.skipif(sys.platform == "win32", reason="on Windows the pipe is real")
def test_windows_pipe_elsewhere_is_one_clear_error():
    sink = make_og_sink("opengloves:pipe:right", None)
    assert sink.path == r"\\.\pipe\vrapplication\input\glove\v2\right" and sink.format == "pipe_v2"
    with pytest.raises(SinkError, match="only on Windows"):
        sink.open()


def test_pipe_auto_takes_the_profile_hand(left_hand, camera):
    sink = make_og_sink("opengloves:pipe:auto", ComponentContext(hand=left_hand, camera=camera))
    assert sink.path.endswith("\\v2\\left")


@pytest.mark.parametrize("url, msg", [
    ("opengloves:", "missing path"),
    ("opengloves:/tmp/x?format=json", "format"),
    ("opengloves:/tmp/x?rate=fast", "must be a number"),
    ("opengloves:/tmp/x?rate=-1", "within"),
    ("opengloves:/tmp/x?colour=1", "bad option"),
    ("opengloves:pipe:middle", "left|right|auto"),
    ("hid:file:/tmp/x", "expected opengloves:"),
])
def test_bad_urls(url, msg):
    with pytest.raises(SinkError, match=msg):
        make_og_sink(url, None)


def test_missing_serial_port_and_odd_baud(tmp_path, pty_pair):
    with pytest.raises(SinkError, match="does not exist"):  # the folder: refused when the URL is read
        make_og_sink(f"opengloves:{tmp_path}/nodir/ttyX", None)
    _, name = pty_pair
    with pytest.raises(SinkError, match="not a standard rate"):
        make_og_sink(f"opengloves:{name}?baud=12345", None).open()
