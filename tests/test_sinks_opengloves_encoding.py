"""OpenGloves mapping and wire formats: lines and pipe structs parse back to the pose's values."""

from __future__ import annotations

import ctypes
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from glovedrv.joints import FINGERS, JOINTS
from glovedrv.sinks.opengloves import (
    MAX_ANALOG,
    PIPE_V2,
    decode_alpha,
    encode_alpha,
    limit_arrays,
    map_angles,
    pack_pipe_v2,
    unpack_pipe_v2,
)

Q = 1.0 / MAX_ANALOG + 1e-9  # one quantisation step


def ranges(hand):
    """{finger: {joint: (lo, hi)}} straight from the profile model."""
    return {f: {j: tuple(getattr(getattr(hand.limits_deg, f), j)) for j in JOINTS[f]} for f in FINGERS}


def expected(angles, hand):
    """The documented mapping, written out joint by joint by name."""
    r = ranges(hand)

    def n(f, j, v):
        lo, hi = r[f][j]
        return min(max((v - lo) / (hi - lo), 0.0), 1.0)

    out = {}
    for i, f in enumerate(FINGERS):
        a = dict(zip(JOINTS[f], angles[i], strict=True))
        if f == "thumb":
            names = ("cm_palmar", "mp", "ip")
            total = sum(a[j] for j in names)
            lo, hi = sum(r[f][j][0] for j in names), sum(r[f][j][1] for j in names)
            curl = min(max((total - lo) / (hi - lo), 0), 1)
            joints = [n(f, "cm_palmar", a["cm_palmar"]), n(f, "mp", a["mp"]), n(f, "ip", a["ip"]), curl]
            splay = 2 * n(f, "cm_radial", a["cm_radial"]) - 1
        else:
            names = ("mp_flex", "pip", "dip")
            total = sum(a[j] for j in names)
            lo, hi = sum(r[f][j][0] for j in names), sum(r[f][j][1] for j in names)
            curl = min(max((total - lo) / (hi - lo), 0), 1)
            joints = [curl, n(f, "mp_flex", a["mp_flex"]), n(f, "pip", a["pip"]), n(f, "dip", a["dip"])]
            alo, ahi = r[f]["mp_abd"]
            splay = a["mp_abd"] / ahi if a["mp_abd"] >= 0 else a["mp_abd"] / -alo
        out[f] = {"curl": curl, "joints": joints, "splay": max(min(splay, 1), -1)}
    return out


def random_angles(draw_fracs, hand):
    lo, hi = limit_arrays(hand.limits_deg)
    return lo + np.asarray(draw_fracs).reshape(5, 4) * (hi - lo)


@settings(max_examples=60, deadline=None)
@given(fracs=st.lists(st.floats(-0.1, 1.1, allow_nan=False), min_size=20, max_size=20))
def test_alpha_line_parses_back_to_the_documented_mapping(fracs, hand):
    a = random_angles(fracs, hand)
    lo, hi = limit_arrays(hand.limits_deg)
    line = encode_alpha(map_angles(a, lo, hi))
    assert line.endswith("\n") and line.count("\n") == 1 and line.isascii()
    got = decode_alpha(line)
    want = expected(a, hand)
    for i, f in enumerate(FINGERS):
        assert got["curl"][i] == pytest.approx(want[f]["curl"], abs=Q)
        assert got["joints"][i] == pytest.approx(want[f]["joints"], abs=Q)
        assert got["splay"][i] == pytest.approx(want[f]["splay"], abs=2 * Q)


def test_line_grammar_is_what_the_driver_tokenises():
    lo, hi = limit_arrays()
    line = encode_alpha(map_angles(np.full((5, 4), 30.0), lo, hi))
    body = line[:-1]
    # every token: a single key letter or a bracketed long key, then digits (buttons have none)
    tokens = re.findall(r"\([A-Z]+\)\d*|[A-Z]\d*", body)
    assert "".join(tokens) == body
    keys = [re.match(r"\(?[A-Z]+\)?", t).group(0) for t in tokens]
    assert keys[:5] == list("ABCDE")
    assert keys[5:10] == ["(AB)", "(BB)", "(CB)", "(DB)", "(EB)"]
    assert keys[10:29] == [f"({c}A{j})" for c in "ABCDE" for j in "ABCD" if (c, j) != ("A", "D")]  # v0.5.2
    assert "P" in keys


def test_open_hand_and_fist(hand):
    lo, hi = limit_arrays(hand.limits_deg)
    open_hand = lo.copy()
    open_hand[1:, 1] = 0.0  # abduction 0 = straight fingers
    got = decode_alpha(encode_alpha(map_angles(open_hand, lo, hi)))
    assert got["curl"] == [0.0] * 5 and got["trigger"] == 0.0 and got["buttons"] == []
    assert got["splay"][0] == pytest.approx(-1.0) and got["splay"][1:] == pytest.approx([0.0] * 4, abs=2 * Q)
    fist = hi.copy()
    fist[1:, 1] = 0.0
    got = decode_alpha(encode_alpha(map_angles(fist, lo, hi)))
    assert got["curl"] == [1.0] * 5 and got["joints"] == [[1.0] * 4] * 5
    assert got["trigger"] == 1.0 and got["buttons"] == ["I", "L", "M"]


def test_splay_sign_and_asymmetric_ranges():
    lo, hi = limit_arrays()
    lo[1, 1], hi[1, 1] = -10.0, 30.0
    a = np.zeros((5, 4))
    a[1, 1], a[2, 1], a[3, 1] = -5.0, 12.5, -25.0
    fr = map_angles(a, lo, hi)
    assert fr.splay[1:4] == pytest.approx([-0.5, 0.5, -1.0])
    assert map_angles(a, lo, hi, splay_sign=-1.0).splay[1:4] == pytest.approx([0.5, -0.5, 1.0])


def test_options_drop_parts_and_an_all_zero_line_is_avoided():
    lo, hi = limit_arrays()
    fr = map_angles(lo.copy(), lo, hi, gestures=False)
    line = encode_alpha(fr, joints=False, splay=False, gestures=False)
    assert line == "A1B0C0D0E0\n"  # the develop driver drops an all-zero packet as empty
    assert "(" not in encode_alpha(fr, joints=False, splay=False) and "P" in encode_alpha(fr, joints=False,
                                                                                          splay=False)
    half = encode_alpha(map_angles(hi * 0.5 + lo * 0.5, lo, hi), max_value=1023)
    assert decode_alpha(half, max_value=1023)["curl"][2] == pytest.approx(0.5, abs=1 / 1023)


class V2PipeData(ctypes.Structure):
    """The driver's NamedPipeInputDataVersion::v2, with the C compiler's natural alignment."""

    _fields_ = [("flexion", (ctypes.c_float * 4) * 5), ("splay", ctypes.c_float * 5), ("joy_x", ctypes.c_float),
                ("joy_y", ctypes.c_float), ("joy_button", ctypes.c_bool), ("trigger_button", ctypes.c_bool),
                ("a_button", ctypes.c_bool), ("b_button", ctypes.c_bool), ("grab", ctypes.c_bool),
                ("pinch", ctypes.c_bool), ("menu", ctypes.c_bool), ("calibrate", ctypes.c_bool),
                ("trigger_value", ctypes.c_float)]


def test_pipe_v2_struct_matches_the_c_layout(hand):
    assert ctypes.sizeof(V2PipeData) == PIPE_V2.size == 120 and V2PipeData.trigger_value.offset == 116
    lo, hi = limit_arrays(hand.limits_deg)
    a = lo + 0.8 * (hi - lo)
    fr = map_angles(a, lo, hi)
    raw = pack_pipe_v2(fr)
    c = V2PipeData.from_buffer_copy(raw)
    np.testing.assert_allclose(np.array([list(r) for r in c.flexion]), fr.joints, atol=1e-6)
    np.testing.assert_allclose(list(c.splay), fr.splay, atol=1e-6)
    assert (c.grab, c.pinch, c.trigger_button, c.menu) == (True, True, True, False)
    assert c.trigger_value == pytest.approx(fr.trigger, abs=1e-6)
    back = unpack_pipe_v2(raw)
    np.testing.assert_allclose(back["flexion"], fr.joints, atol=1e-6)
