"""The glove's HID descriptor and reports, checked with hid-tools' independent parser."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

hid = pytest.importorskip("hidtools.hid")
hut = pytest.importorskip("hidtools.hut")

from glovedrv.joints import FINGERS  # noqa: E402
from glovedrv.pose import WristPose  # noqa: E402
from glovedrv.sinks.hid.descriptor import (  # noqa: E402
    GLOVE_DESCRIPTOR,
    PAGE_ORDINAL,
    PAGE_VENDOR,
    PAGE_VR,
    REPORT_ID,
    REPORT_SIZE,
    SOURCE_CODES,
    USAGE_VR_FLEXOR,
    USAGE_VR_GLOVE,
    VENDOR_USAGES,
)
from glovedrv.sinks.hid.report import decode_report, pack_report  # noqa: E402
from glovedrv.types import Estimate, FingerState  # noqa: E402

SOURCES = sorted(SOURCE_CODES)


def make_estimate(angles, *, hand="right", wrist=None, visible=(True,) * 5, conf=(0.5,) * 5,
                  sources=("ik",) * 5, present=True) -> Estimate:
    fingers = {f: FingerState(bool(visible[i]), sources[i], float(conf[i])) for i, f in enumerate(FINGERS)}
    return Estimate(seq=1, timestamp_ns=123, hand=hand, angles_deg=np.asarray(angles, dtype=float), wrist=wrist,
                    fingers=fingers, hand_present=present)


@pytest.fixture(scope="module")
def rdesc():
    return hid.ReportDescriptor.from_bytes(list(GLOVE_DESCRIPTOR))


def fields_by_role(rdesc):
    """{(finger, joint_index) | (finger, vendor name) | vendor name: HidField} from the parsed descriptor."""
    report = rdesc.input_reports[REPORT_ID]
    out = {}
    flexor_seen = 0
    names = {v: k for k, v in VENDOR_USAGES.items()}
    for f in report.fields:
        if f.is_const:
            continue
        page, u = f.usage >> 16, f.usage & 0xFFFF
        if page == PAGE_ORDINAL:
            if u == 1:
                flexor_seen += 1
            out[(FINGERS[flexor_seen - 1], u - 1)] = f
        elif page == PAGE_VENDOR and u < 0x10:
            out[(FINGERS[flexor_seen - 1], names[u])] = f
        elif page == PAGE_VENDOR:
            out[names[u]] = f
        else:
            raise AssertionError(f"unexpected usage {f.usage:#x}")
    return out


def test_usage_ids_match_the_hut(rdesc):
    # hid-tools ships its own copy of the HID Usage Tables: our constants must name the same usages.
    assert hut.HUT[PAGE_VR].page_name == "VR Controls"
    assert hut.HUT[PAGE_VR][USAGE_VR_GLOVE].name == "Glove"
    assert hut.HUT[PAGE_VR][USAGE_VR_FLEXOR].name == "Flexor"


def test_descriptor_structure(rdesc):
    assert 0 < len(GLOVE_DESCRIPTOR) <= 4096
    report = rdesc.input_reports[REPORT_ID]
    assert list(rdesc.input_reports) == [REPORT_ID]
    assert not rdesc.output_reports and not rdesc.feature_reports
    assert report.size == REPORT_SIZE  # hid-tools counts the report ID byte
    assert {f.application for f in report.fields} == {(PAGE_VR << 16) | USAGE_VR_GLOVE}
    fields = fields_by_role(rdesc)
    for f in FINGERS:
        for j in range(4):
            fld = fields[(f, j)]
            assert fld.physical == (PAGE_VR << 16) | USAGE_VR_FLEXOR
            assert (fld.size, fld.logical_min, fld.logical_max) == (16, -18000, 18000)
            assert str(hid.HidUnit.from_value(fld.unit)) == "EnglishRotation: deg" and fld.unit_exp == -2
        assert fields[(f, "confidence")].logical_max == 100
        assert fields[(f, "visible")].size == 1
        assert fields[(f, "source")].size == 4
    assert str(hid.HidUnit.from_value(fields["wrist_x"].unit)) == "SILinear: cm"
    # one Flexor physical collection per finger, inside one Glove application collection
    text = GLOVE_DESCRIPTOR.hex()
    assert text.count("a100") >= 5 and text.startswith("05030904a101")


def test_bit_offsets_are_the_documented_layout(rdesc):
    fields = fields_by_role(rdesc)
    for i, f in enumerate(FINGERS):
        base = 8 + i * 80  # bits; byte 0 is the report ID
        assert [fields[(f, j)].start for j in range(4)] == [base, base + 16, base + 32, base + 48]
        assert fields[(f, "confidence")].start == base + 64
        assert fields[(f, "visible")].start == base + 72
        assert fields[(f, "source")].start == base + 73
    assert fields["left_hand"].start == 51 * 8
    assert fields["wrist_x"].start == 52 * 8 and fields["wrist_yaw"].start == 62 * 8


angle = st.floats(-179.99, 179.99, allow_nan=False)
unit_interval = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    angles=st.lists(angle, min_size=20, max_size=20),
    conf=st.lists(unit_interval, min_size=5, max_size=5),
    visible=st.lists(st.booleans(), min_size=5, max_size=5),
    sources=st.lists(st.sampled_from(SOURCES), min_size=5, max_size=5),
    hand=st.sampled_from(["right", "left"]),
    present=st.booleans(),
    pos=st.lists(st.floats(-3000, 3000, allow_nan=False), min_size=3, max_size=3),
    rot=st.lists(angle, min_size=3, max_size=3),
)
def test_reports_parse_back_to_the_pose_with_hid_tools(angles, conf, visible, sources, hand, present, pos, rot):
    rd = hid.ReportDescriptor.from_bytes(list(GLOVE_DESCRIPTOR))
    fields = fields_by_role(rd)
    a = np.array(angles).reshape(5, 4)
    est = make_estimate(a, hand=hand, wrist=WristPose(tuple(pos), tuple(rot)), visible=visible, conf=conf,
                        sources=sources, present=present)
    data = pack_report(est)
    assert len(data) == REPORT_SIZE and data[0] == REPORT_ID
    raw = list(data)
    for i, f in enumerate(FINGERS):
        got = np.array([fields[(f, j)].get_values(raw)[0] for j in range(4)]) / 100.0
        np.testing.assert_allclose(got, a[i], atol=0.005 + 1e-9)
        assert fields[(f, "confidence")].get_values(raw)[0] == round(conf[i] * 100)
        assert fields[(f, "visible")].get_values(raw)[0] == int(visible[i])
        assert fields[(f, "source")].get_values(raw)[0] == SOURCE_CODES[sources[i]]
    assert fields["left_hand"].get_values(raw)[0] == int(hand == "left")
    assert fields["hand_present"].get_values(raw)[0] == int(present)
    assert fields["wrist_valid"].get_values(raw)[0] == 1
    xyz = [fields[k].get_values(raw)[0] / 10.0 for k in ("wrist_x", "wrist_y", "wrist_z")]
    np.testing.assert_allclose(xyz, pos, atol=0.05 + 1e-9)
    rpy = [fields[k].get_values(raw)[0] / 100.0 for k in ("wrist_roll", "wrist_pitch", "wrist_yaw")]
    np.testing.assert_allclose(rpy, rot, atol=0.005 + 1e-9)
    # our own decoder agrees with hid-tools
    dec = decode_report(data)
    np.testing.assert_allclose(dec.angles_deg, a, atol=0.005 + 1e-9)
    assert dec.hand == hand and dec.hand_present == present
    assert list(dec.visible) == list(visible) and list(dec.source) == list(sources)


def test_clipping_nan_and_missing_wrist(rdesc):
    a = np.zeros((5, 4))
    a[0, 0], a[1, 2], a[2, 3] = 250.0, -400.0, np.nan
    est = make_estimate(a, wrist=None, conf=(1.7, -1, 0.25, np.nan, 1.0),
                        sources=("ik", "bogus", "hold", "none", "table"))
    data = pack_report(est)
    dec = decode_report(data)
    assert dec.angles_deg[0, 0] == 180.0 and dec.angles_deg[1, 2] == -180.0 and dec.angles_deg[2, 3] == 0.0
    assert dec.confidence[:4] == (1.0, 0.0, 0.25, 0.0)
    assert dec.source[1] == "other"
    assert dec.wrist_position_mm is None
    fields = fields_by_role(rdesc)
    assert fields["wrist_valid"].get_values(list(data))[0] == 0


def test_source_codes_agree_with_the_udp_protocol():
    protocol = pytest.importorskip("glovedrv.sinks.protocol")
    shared = set(SOURCE_CODES) & set(protocol.SOURCE_CODES) - {"other"}
    assert shared >= {"none", "ik", "table", "aspect_table", "continuation", "shadow", "hold"}
    assert {k: SOURCE_CODES[k] for k in shared} == {k: protocol.SOURCE_CODES[k] for k in shared}
    assert max(SOURCE_CODES.values()) < 16


def test_decode_rejects_wrong_size_and_id():
    data = bytearray(pack_report(make_estimate(np.zeros((5, 4)))))
    with pytest.raises(ValueError, match="64 bytes"):
        decode_report(bytes(data[:-1]))
    data[0] = 2
    with pytest.raises(ValueError, match="report ID"):
        decode_report(bytes(data))
