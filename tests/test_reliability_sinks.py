"""Fault suite, sinks: peers that vanish, refuse, block or disappear as devices.

Every case runs the real daemon (source and pipeline doubles) with the real sink and a
``ListSink`` beside it. What must hold each time: the other sink and capture do not
notice (no gap in what the ListSink got), the faulty sink is isolated (its worker
reports it, the daemon keeps running) and it delivers again once its peer is back.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time

import pytest
from test_daemon_doubles import BlockingSink, ListSink, PipelineDouble, SourceDouble

from glovedrv.daemon import Daemon, DaemonConfig
from glovedrv.daemon.sinkworker import SinkPolicy
from glovedrv.sinks.hid.report import decode_report
from glovedrv.sinks.hid.sink import HidSink
from glovedrv.sinks.osc import OscSink
from glovedrv.sinks.protocol import decode
from glovedrv.sinks.udp import UdpSink


def free_udp_port() -> int:
    """A loopback UDP port nobody listens on (bound, then closed)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Receiver:
    """A UDP socket bound to a *given* loopback port, collecting datagrams on a thread."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.got: list[bytes] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.got.append(self.sock.recv(65536))
            except TimeoutError:
                continue
            except OSError:
                return

    def close(self) -> None:
        self._stop.set()
        self._t.join(1)
        self.sock.close()


BOUND_S = 30.0  # every wait below ends when its condition holds; this only bounds a failure


def wait(cond, timeout_s: float = BOUND_S) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


class Bench:
    """The daemon with ``sinks`` + a ListSink ("witness") on a background thread at 200 fps."""

    def __init__(self, *sinks, policy: SinkPolicy = SinkPolicy()) -> None:
        self.witness = ListSink("witness")
        self.d = Daemon(SourceDouble(n=None, fps=200), PipelineDouble(), [*sinks, self.witness],
                        config=DaemonConfig(stats_interval_s=0, sink_policy=policy))
        self.t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        with self.d:
            self.d.run()

    def worker(self, i: int = 0):
        return self.d.workers[i]

    def witness_is_gapless(self) -> None:
        """The healthy sink goes on receiving (50 more estimates; one stalled by its neighbour would not get
        them within the bound), and every estimate it missed is one the hand-offs counted as dropped
        (the daemon's latest frame or the witness's own latest estimate, under CPU contention): none lost
        unaccounted."""
        goal = len(self.witness.got) + 50
        assert wait(lambda: len(self.witness.got) >= goal), "the healthy sink stopped receiving"
        seqs = [e.seq for e in self.witness.got]
        st = self.d.status()  # after: the counters cover at least what the snapshot above missed
        assert seqs == sorted(set(seqs)), "the healthy sink got estimates out of order or twice"
        missed = seqs[-1] - seqs[0] + 1 - len(seqs)
        counted = self.d.workers[-1].dropped + st["source"]["dropped"]
        assert missed <= counted, f"the healthy sink missed {missed} estimates, {counted} counted as dropped"
        assert st["running"]

    def __enter__(self) -> Bench:
        self.t.start()
        assert wait(lambda: len(self.witness.got) >= 5)
        return self

    def frames_later(self, n: int) -> None:
        """Wait until the daemon has processed ``n`` more frames (at 200 fps, n / 200 s on an idle machine)."""
        goal = self.d.processed + n
        assert wait(lambda: self.d.processed >= goal), f"the daemon did not process {n} more frames"

    def __exit__(self, *exc) -> None:
        self.d.stop("test end")
        self.t.join(BOUND_S)
        assert not self.t.is_alive(), "daemon did not shut down"


def test_udp_to_a_closed_port_is_not_an_error_and_delivers_once_a_listener_appears():
    port = free_udp_port()
    udp = UdpSink(f"udp://127.0.0.1:{port}")
    with Bench(udp) as b:
        w = b.worker(0)
        assert wait(lambda: w.sent > 50), w.status()  # 50 datagrams into ICMP port-unreachable
        assert w.state == "ok" and w.failures == 0, w.status()
        rx = Receiver(port)
        try:
            assert wait(lambda: len(rx.got) >= 10), "no datagram after the listener appeared"
            pk = [decode(x) for x in rx.got]
            assert [p.counter for p in pk] == sorted(p.counter for p in pk)
        finally:
            rx.close()
        b.witness_is_gapless()


def test_udp_connected_refusal_from_a_peer_that_left_is_isolated():
    """Some stacks report ICMP refusals on the next sendto: the sink drops the frame, nothing more."""
    port = free_udp_port()
    udp = UdpSink(f"udp://127.0.0.1:{port}")
    udp.open()
    udp._sock.connect(("127.0.0.1", port))  # connected UDP socket: refusals become ConnectionRefusedError
    with Bench(udp) as b:
        b.frames_later(80)  # each of them refused by the peer that left
        assert b.worker(0).state == "ok" and b.worker(0).failures == 0
        b.witness_is_gapless()


def test_osc_receiver_gone_and_back():
    port = free_udp_port()
    osc = OscSink(f"osc://127.0.0.1:{port}?rate=0")
    rx = Receiver(port)
    with Bench(osc) as b:
        assert wait(lambda: len(rx.got) >= 5)
        rx.close()  # VRChat quits
        sent = b.worker(0).sent
        b.frames_later(100)
        assert wait(lambda: b.worker(0).sent >= sent + 50), b.worker(0).status()  # sent into the void
        assert b.worker(0).state == "ok" and b.worker(0).failures == 0
        rx = Receiver(port)  # ... and starts again on the same port
        try:
            assert wait(lambda: len(rx.got) >= 5), "the OSC sink did not reach the returning receiver"
            assert all(x.startswith(b"#bundle") for x in rx.got)
        finally:
            rx.close()
        b.witness_is_gapless()


def test_hid_fifo_reader_gone_and_back(tmp_path):
    fifo = tmp_path / "glove.fifo"
    os.mkfifo(fifo)
    hid = HidSink(f"hid:file:{fifo}")

    def read_some(n: int) -> list[bytes]:
        fd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
        got, buf = [], b""
        end = time.monotonic() + BOUND_S
        try:
            while len(got) < n and time.monotonic() < end:
                try:
                    chunk = os.read(fd, 64 * 16)
                except BlockingIOError:
                    chunk = b""
                buf += chunk
                while len(buf) >= 64:
                    got.append(buf[:64])
                    buf = buf[64:]
                time.sleep(0.005)
        finally:
            os.close(fd)  # the reader goes away (EPIPE for the writer)
        return got

    with Bench(hid) as b:
        first = read_some(5)
        assert len(first) >= 5 and decode_report(first[0]) is not None
        assert wait(lambda: hid.dropped > 0), b.worker(0).status()  # no reader: reports are dropped ...
        assert b.worker(0).state == "ok" and b.worker(0).failures == 0  # ... and the sink is not failed
        again = read_some(5)  # a new reader: reports flow again (reopen every 0.5 s)
        assert len(again) >= 5
        assert hid.dropped > 0
        b.witness_is_gapless()


def test_hid_character_device_removed_is_isolated_and_reported(tmp_path):
    """A pty slave stands in for /dev/hidg0; closing the master removes the device (EIO, then ENOENT)."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.close(slave)
    hid = HidSink(f"hid:file:{path}")
    drained = []

    def drain() -> None:
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:
                return
            if not data:
                return
            drained.append(data)

    t = threading.Thread(target=drain, daemon=True)
    t.start()
    with Bench(hid, policy=SinkPolicy(max_failures=3, backoff_s=0.05, backoff_max_s=0.1)) as b:
        assert wait(lambda: b.worker(0).sent >= 5)
        os.close(master)  # the device is gone
        assert wait(lambda: b.worker(0).state in ("backoff", "disabled")), b.worker(0).status()
        assert wait(lambda: b.worker(0).state == "disabled"), b.worker(0).status()
        assert "hid:file:" in b.worker(0).last_error or b.worker(0).last_error
        b.witness_is_gapless()
    t.join(1)


def test_a_blocked_sink_isolated_then_recovers_when_its_peer_returns():
    blocking = BlockingSink("stuck")
    with Bench(blocking) as b:
        w = b.worker(0)
        assert wait(lambda: w.dropped > 50), w.status()  # latest-wins: nothing queues up
        assert len(blocking.got) == 0
        b.witness_is_gapless()
        cap = b.d.status()["source"]["frames"]
        assert cap > 80  # capture never waited for the stuck sink
        blocking.release.set()  # the device answers again
        assert wait(lambda: len(blocking.got) >= 20), "the released sink did not resume"
        assert w.state == "ok"


@pytest.mark.parametrize("fail_for", [1, 3])
def test_a_sink_whose_peer_returns_within_the_backoff_budget_recovers_by_itself(fail_for):
    """Failures below max_failures: backoff then success; beyond it the sink is disabled until a reload
    (tests/test_daemon_control.py::test_reload_reenables_a_disabled_sink)."""
    from test_daemon_doubles import RaisingSink

    s = RaisingSink(fail_first=fail_for, name="flaky")
    with Bench(s, policy=SinkPolicy(max_failures=5, backoff_s=0.02, backoff_max_s=0.05)) as b:
        assert wait(lambda: len(s.got) >= 10), b.worker(0).status()
        assert b.worker(0).state == "ok" and b.worker(0).failures == fail_for
        b.witness_is_gapless()


def test_a_disabled_sink_is_retried_slowly_and_recovers_when_its_peer_returns(caplog):
    """Past max_failures the sink is disabled, but still tried every disabled_retry_s: a device back
    after a long outage streams again without a reload."""
    from test_daemon_doubles import RaisingSink

    s = RaisingSink(fail_first=6, name="long-outage")
    policy = SinkPolicy(max_failures=2, backoff_s=0.01, backoff_max_s=0.02, disabled_retry_s=0.1)
    with caplog.at_level(logging.WARNING), Bench(s, policy=policy) as b:
        assert wait(lambda: b.worker(0).state == "disabled"), b.worker(0).status()
        assert wait(lambda: len(s.got) >= 5), b.worker(0).status()
        assert b.worker(0).state == "ok" and b.worker(0).failures == 6
        b.witness_is_gapless()
    assert "disabled after 2 failures" in caplog.text and "working again" in caplog.text
