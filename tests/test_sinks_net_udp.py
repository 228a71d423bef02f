"""UDP sink (binary and JSON lines) and the `glovedrv listen` reference consumer, loopback only."""

from __future__ import annotations

import json
import logging
import re
import socket
import threading
import time

import numpy as np
import pytest
from test_daemon_doubles import UdpCollector

from glovedrv.cli.main import main
from glovedrv.client import DatagramError, decode_datagram
from glovedrv.errors import SinkError
from glovedrv.joints import FINGERS
from glovedrv.sinks.protocol import decode
from glovedrv.sinks.udp import UdpSink
from glovedrv.types import Estimate, FingerState


def est(seq, ts=None):
    a = np.full((5, 4), float(seq % 50))
    return Estimate(seq, time.monotonic_ns() if ts is None else ts, "right", a, None,
                    {f: FingerState(True, "ik", 1.0) for f in FINGERS})


def test_binary_datagrams_arrive_in_order_with_counters():
    with UdpCollector() as col, UdpSink(f"udp://127.0.0.1:{col.port}") as sink:
        for s in range(5):
            sink.send(est(s * 2))
        assert col.wait_for(5)
    pk = [decode(b) for _, b in col.packets]
    assert [p.seq for p in pk] == [0, 2, 4, 6, 8] and [p.counter for p in pk] == [0, 1, 2, 3, 4]
    assert all(p.sender_latency_us is not None and p.sender_latency_us < 1_000_000 for p in pk)


def test_json_lines_mode_sends_the_estimate_json():
    with UdpCollector() as col, UdpSink(f"udp://127.0.0.1:{col.port}?format=json") as sink:
        e = est(3)
        sink.send(e)
        assert col.wait_for(1)
    raw = col.packets[0][1]
    assert raw.endswith(b"\n")
    d = json.loads(raw)
    assert d["seq"] == 3 and d["timestamp_ns"] == e.timestamp_ns and d["packet"] == 0
    assert d["angles_deg"] == e.to_json_dict()["angles_deg"] and set(d["fingers"]) == set(FINGERS)


def test_no_listener_is_not_an_error():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # now nobody listens there
    with UdpSink(f"udp://127.0.0.1:{port}") as sink:
        for s in range(3):
            sink.send(est(s))


def test_defaults_and_url_errors():
    s = UdpSink("udp://")
    assert (s.target.host, s.target.port, s.format) == ("127.0.0.1", 9301, "binary")
    for bad, msg in [("udp://h:99999", "out of range"), ("udp://h:1?format=xml", "format"),
                     ("udp://h:1?colour=red", "unknown option"), ("udp://h:1/path", "unexpected path")]:
        with pytest.raises(SinkError, match=msg):
            UdpSink(bad)


def test_non_loopback_destination_is_warned_about(caplog):
    with caplog.at_level(logging.WARNING, logger="glovedrv.sinks"):
        UdpSink("udp://192.0.2.10:9301").open()  # TEST-NET-1: never routed, nothing is sent
    assert "non-loopback" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="glovedrv.sinks"):
        UdpSink("udp://localhost:9301").open()
    assert "non-loopback" not in caplog.text


def test_decode_datagram_rejects_garbage():
    with pytest.raises(DatagramError):
        decode_datagram(b"hello", "auto")
    with pytest.raises(DatagramError, match="not an estimate"):
        decode_datagram(b'{"a": 1}', "auto")


def free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.parametrize("fmt", ["binary", "json"])
def test_listen_command_prints_records_and_reports(fmt, tmp_path, capsys, monkeypatch):
    from glovedrv.client import Receiver

    port = free_udp_port()
    rec = tmp_path / "rec.jsonl"
    url = f"udp://127.0.0.1:{port}" + ("?format=json" if fmt == "json" else "")
    bound = threading.Event()
    real_open = Receiver.open

    def open_then_say_so(self):  # the listener's socket is bound once open() returns
        real_open(self)
        bound.set()

    monkeypatch.setattr(Receiver, "open", open_then_say_so)

    def sender():
        assert bound.wait(60), "listen never bound its port"
        with UdpSink(url) as sink:
            for s in range(8):
                if s == 4:
                    sink.sent += 1  # simulate one datagram lost on the way
                    continue
                sink.send(est(s))
                time.sleep(0.005)

    t = threading.Thread(target=sender)
    t.start()
    # --count ends it; --duration only bounds a failure
    rc = main(["listen", "--port", str(port), "--count", "7", "--duration", "60", "--json", "--record", str(rec)])
    t.join()
    assert rc == 0
    out, err = capsys.readouterr()
    lines = [json.loads(x) for x in out.splitlines()]
    assert [d["seq"] for d in lines] == [0, 1, 2, 3, 5, 6, 7]
    m = re.search(r"received (\d+), lost (\d+)", err)
    assert m and m.groups() == ("7", "1")
    assert re.search(r"latency p50 [\d.]+ ms", err)
    recorded = [json.loads(x) for x in rec.read_text().splitlines()]
    assert len(recorded) == 7 and all("recv_ns" in r for r in recorded)


def test_listen_reports_a_busy_port(capsys):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        assert main(["listen", "--port", str(s.getsockname()[1]), "--count", "1"]) == 2
    finally:
        s.close()
    assert "cannot listen" in capsys.readouterr().err
