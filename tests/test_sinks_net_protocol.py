"""The binary UDP packet: layout, round trip, rejection of foreign datagrams."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from glovedrv.joints import FINGERS, FLAT_NAMES
from glovedrv.pose import WristPose
from glovedrv.sinks.protocol import PACKET_SIZE, SOURCE_CODES, PacketError, decode, encode
from glovedrv.types import Estimate, FingerState


def make(seq=7, ts=123_456_789_000, hand="right", wrist=True, present=True, angles=None, sources=None):
    a = np.arange(20, dtype=float).reshape(5, 4) * 1.5 if angles is None else angles
    sources = sources or ["aspect_table", "ik", "table", "continuation", "shadow"]
    fingers = {f: FingerState(i % 2 == 1, sources[i], 0.1 * (i + 1)) for i, f in enumerate(FINGERS)}
    w = WristPose((10.0, -20.0, 350.0), (5.0, -10.0, 90.0)) if wrist else None
    return Estimate(seq, ts, hand, a, w, fingers, hand_present=present)


def test_layout_matches_the_documented_offsets():
    est = make()
    b = encode(est, counter=42, sender_latency_us=1234)
    assert len(b) == PACKET_SIZE == 176
    assert b[:4] == b"GLVD" and b[4] == 1 and b[5] == 0b11 and b[6] == 0 and b[7] == 5
    assert struct.unpack_from("<IIQQ", b, 8) == (42, 1234, 7, 123_456_789_000)
    angles = struct.unpack_from("<20f", b, 32)
    assert angles[FLAT_NAMES.index("index.pip")] == pytest.approx(est.angles_deg[1, 2])
    assert struct.unpack_from("<3f", b, 112) == (10.0, -20.0, 350.0)
    assert struct.unpack_from("<3f", b, 124) == (5.0, -10.0, 90.0)
    vis, code, _res, conf = struct.unpack_from("<BBHf", b, 136 + 8 * 3)  # ring
    assert (vis, code) == (1, SOURCE_CODES["continuation"]) and conf == pytest.approx(0.4)


def test_round_trip_keeps_every_field():
    est = make(hand="left", wrist=False, present=False)
    p = decode(encode(est, counter=3))
    assert (p.seq, p.timestamp_ns, p.hand, p.hand_present, p.wrist, p.counter) == (7, est.timestamp_ns, "left",
                                                                                  False, None, 3)
    assert p.sender_latency_us is None
    assert np.allclose(p.angles_deg, est.angles_deg)
    assert {f: s.source for f, s in p.fingers.items()} == {f: s.source for f, s in est.fingers.items()}
    assert p.to_estimate().to_json_dict()["fingers"] == est.to_json_dict()["fingers"]


def test_unknown_source_name_becomes_other():
    p = decode(encode(make(sources=["magic", "ik", "ik", "ik", "ik"])))
    assert p.fingers["thumb"].source == "other"


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-180, 180, width=32), min_size=20, max_size=20),
       st.integers(0, 2**64 - 1), st.integers(0, 2**63), st.integers(0, 2**32 - 1))
def test_round_trip_property(vals, seq, ts, counter):
    a = np.array(vals, dtype=float).reshape(5, 4)
    p = decode(encode(make(seq=seq, ts=ts, angles=a), counter=counter))
    assert np.array_equal(p.angles_deg, a) and p.seq == seq and p.timestamp_ns == ts and p.counter == counter


@pytest.mark.parametrize("data, msg", [
    (b"", "shorter"),
    (b"XXXX" + bytes(172), "bad magic"),
    (b'{"seq": 1}' + bytes(30), "bad magic"),
    (b"GLVD\x02" + bytes(171), "version 2"),
    (b"GLVD\x01" + bytes(100), "must be 176 bytes"),
])
def test_foreign_datagrams_are_rejected_with_a_reason(data, msg):
    with pytest.raises(PacketError, match=msg):
        decode(data)


def test_bad_estimates_are_refused():
    with pytest.raises(ValueError, match="hand"):
        encode(make(hand="both"))
    with pytest.raises(ValueError, match="shape"):
        encode(make(angles=np.zeros((4, 4))))


def test_every_built_in_strategy_has_its_own_source_code_in_udp_and_hid():
    import re
    from pathlib import Path

    from glovedrv.plugins import collect, get_plugin_manager
    from glovedrv.sinks.hid.report import decode_report, pack_report
    from glovedrv.sinks.protocol import KNOWN_SOURCE_CODES, OTHER_CODE

    names = set(collect(get_plugin_manager(load_entrypoints=False)).strategies)
    assert {"posture", "continuation_plus", "shadow_plus", "ik", "table"} <= names
    assert names <= set(KNOWN_SOURCE_CODES)
    assert len(set(KNOWN_SOURCE_CODES.values())) == len(KNOWN_SOURCE_CODES) and OTHER_CODE == 255
    docs = (Path(__file__).parent.parent / "docs" / "protocol.md").read_text()
    for name, code in KNOWN_SOURCE_CODES.items():
        assert re.search(rf"\| {code} \| `{name}` \|", docs), f"docs/protocol.md: no row for source {name}"
        e = Estimate(1, 2, "right", np.zeros((5, 4)), None, {f: FingerState(False, name, 0.5) for f in FINGERS})
        assert decode(encode(e)).fingers["index"].source == name
        assert decode_report(pack_report(e)).source[1] == name
