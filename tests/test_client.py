"""glovedrv.client: datagram decoding and the stream accounting `glovedrv listen` reports."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from glovedrv.client import Datagram, DatagramError, Receiver, StreamStats, decode_datagram
from glovedrv.joints import FINGERS
from glovedrv.sinks.protocol import encode
from glovedrv.sinks.udp import estimate_json_line
from glovedrv.types import Estimate, FingerState

T0 = 10**12


def est(seq: int, ts: int | None = None, hand: str = "right") -> Estimate:
    a = np.arange(20, dtype=float).reshape(5, 4) + seq
    return Estimate(seq, T0 + seq * 33_000_000 if ts is None else ts, hand, a, None,
                    {f: FingerState(i % 2 == 0, "ik", 0.5) for i, f in enumerate(FINGERS)})


def dg(counter: int, seq: int, ts: int | None = None, latency_us: int | None = 900) -> Datagram:
    return decode_datagram(encode(est(seq, ts), counter, latency_us))


def feed(pairs, stats=None):
    st = stats or StreamStats()
    for counter, seq, *ts in pairs:
        st.add(dg(counter, seq, *ts), T0)
    return st


def test_binary_and_json_decode_to_the_same_typed_datagram():
    e = est(7, hand="left")
    b = decode_datagram(encode(e, 3, 1500))
    j = decode_datagram(estimate_json_line(e, 3))
    for d in (b, j):
        assert (d.packet, d.seq, d.hand, d.hand_present) == (3, 7, "left", True)
        assert d.timestamp_ns == e.timestamp_ns and d.angles_deg.shape == (5, 4)
        assert np.allclose(d.angles_deg, e.angles_deg, atol=1e-3)
        assert [d.fingers[f].visible for f in FINGERS] == [True, False, True, False, True]
    assert (b.format, b.sender_latency_us, j.format, j.sender_latency_us) == ("binary", 1500, "json", None)
    with pytest.raises(DatagramError, match="hand"):
        decode_datagram(estimate_json_line(e, 3).replace(b'"left"', b'"both"'))


def test_reordering_is_late_not_loss():
    st = feed([(0, 0), (1, 1), (3, 3), (2, 2), (4, 4)])
    s = st.summary()
    assert (s["lost"], s["late"], s["duplicates"], s["skipped_frames"]) == (0, 1, 0, 0)
    st = feed([(0, 0), (2, 2), (2, 2), (1, 1), (1, 1)])
    assert (st.lost, st.late, st.duplicates) == (0, 1, 2)


def test_network_loss_is_not_counted_as_sender_skips():
    # counter 2 and 3 lost on the way; the sender had also skipped frames 5..7 (seq 4 -> 8)
    st = feed([(0, 0), (1, 1), (4, 4), (5, 8)])
    assert (st.lost, st.skipped_frames) == (2, 3)


@pytest.mark.parametrize("start", [0, 5, 2000, 2**32 - 3])
def test_a_restarted_sender_is_recognised_at_any_counter(start):
    st = feed([(start + k & 0xFFFFFFFF, 100 + k) for k in range(5)])
    later = T0 + 10**9 * 60
    feed([(k, k, later + k * 33_000_000) for k in range(4)], st)
    s = st.summary()
    assert (s["restarts"], s["lost"], s["late"], s["duplicates"]) == (1, 0, 0, 0)
    assert s["received"] == 9


def test_counter_wraparound_is_neither_loss_nor_restart():
    st = feed([(2**32 - 2, 0), (2**32 - 1, 1), (0, 2), (1, 3)])
    assert (st.lost, st.restarts) == (0, 0)


def test_sender_latency_is_reported_across_hosts():
    st = StreamStats()
    for k in range(5):
        st.add(dg(k, k, ts=10**18, latency_us=2000 + 100 * k), T0)  # another host's clock: no local latency
    s = st.summary()
    assert s["latency_ms"] is None
    assert s["sender_latency_ms"]["p50"] == pytest.approx(2.2)
    assert "sender latency p50 2.20 ms" in st.summary_line()


def test_receiver_counts_bad_datagrams_and_yields_good_ones():
    with Receiver(port=0) as rx, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto(b"not a packet", ("127.0.0.1", rx.port))
        assert rx.recv(2.0) is None and rx.stats.bad == 1
        tx.sendto(encode(est(1), 0, 10), ("127.0.0.1", rx.port))
        d = rx.recv(2.0)
        assert d is not None and d.seq == 1 and rx.stats.received == 1
