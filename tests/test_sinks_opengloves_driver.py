"""OpenGloves alpha lines as each driver version decodes them, the pty back channel, hand lost.

``driver_decode`` restates the driver's input decoding from its published key tables
(LucidVR/opengloves-driver: v0.5.2 ``AlphaEncodingManager``, develop ``alpha_encoding_service``):
an unknown key is an error the driver logs, joints not given fall back to the finger's curl, and
the develop driver throws a packet away when everything decodes to zero.
"""

from __future__ import annotations

import os
import re
import select
from dataclasses import replace

import numpy as np
import pytest

from glovedrv.joints import FINGERS
from glovedrv.sinks.opengloves import encode_alpha, limit_arrays, make_og_sink, map_angles
from glovedrv.types import Estimate, FingerState

MAX = 4095
_COMMON = {*"ABCDEFGHIJKLMNOP", *(f"({c}B)" for c in "ABCDE")}
KNOWN = {
    "v0.5.2": _COMMON | {f"({c}A{j})" for c in "ABCDE" for j in "ABCD"} - {"(AAD)"},
    "develop": _COMMON | {f"({c}A{j})" for c in "ABCDE" for j in "ABCD"} | {"Z", "(ZV)", "(ZG)", "(ZH)"},
}


class EmptyPacket(Exception):
    pass


def driver_decode(line: str, version: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(flexion (5, 4), splay (5,), unknown keys) as the driver version reads one line."""
    keys: dict[str, str] = {}
    unknown = []
    for m in re.finditer(r"(\([A-Z]+\)|[A-Z])(\d*)", line):
        if m.group(1) in KNOWN[version]:
            keys[m.group(1)] = m.group(2)
        else:
            unknown.append(m.group(1))
    curl = [int(keys[c]) / MAX if keys.get(c) else -1.0 for c in "ABCDE"]
    flex = np.array([[int(keys[k]) / MAX if keys.get(k := f"({c}A{j})") else curl[i] for j in "ABCD"]
                     for i, c in enumerate("ABCDE")])
    splay = np.array([(int(keys[k]) / MAX - 0.5) * 2 if keys.get(k := f"({c}B)") else 0.0 for c in "ABCDE"])
    trigger = int(keys["P"]) / MAX if keys.get("P") else 0.0
    buttons = [k for k in "HIJKLMNO" if k in keys]
    if version == "develop" and not flex.any() and not splay.any() and not trigger and not buttons:
        raise EmptyPacket(line)
    return flex, splay, unknown


LO, HI = limit_arrays()


@pytest.mark.parametrize("driver", ["v0.5.2", "develop"])
@pytest.mark.parametrize("frac", [0.0, 0.37, 1.0])
def test_each_driver_version_knows_every_key_it_is_sent(driver, frac):
    a = LO + frac * (HI - LO)
    line = encode_alpha(map_angles(a, LO, HI), driver=driver)
    flex, _splay, unknown = driver_decode(line, driver)
    assert unknown == []
    fr = map_angles(a, LO, HI)
    assert np.allclose(flex[:, :3], fr.joints[:, :3], atol=1 / MAX)


def test_the_default_is_the_released_driver():
    sink = make_og_sink("opengloves:/tmp/x", None)
    assert sink.driver == "v0.5.2"
    with pytest.raises(Exception, match="driver"):
        make_og_sink("opengloves:/tmp/x?driver=v0.6", None)


@pytest.mark.parametrize("driver", ["v0.5.2", "develop"])
@pytest.mark.parametrize(("joints", "splay", "max_value"), [(True, True, 4096), (True, False, 4095),
                                                             (False, False, 4095), (False, True, 1000)])
def test_an_open_relaxed_hand_is_never_an_empty_packet(driver, joints, splay, max_value):
    global MAX
    fr = map_angles(LO.copy(), LO, HI, gestures=False)
    line = encode_alpha(fr, joints=joints, splay=splay, gestures=False, driver=driver, max_value=max_value)
    old, MAX = MAX, max_value
    try:
        flex, _, unknown = driver_decode(line, "develop")  # raises EmptyPacket for an empty line
        driver_decode(line, "v0.5.2")
    finally:
        MAX = old
    assert flex[:, :3].max() <= 1 / max_value + 1e-12  # still an open hand
    if driver == "v0.5.2":
        assert "(AAD)" not in line


def est(frac: float, seq: int, present: bool = True) -> Estimate:
    a = LO + frac * (HI - LO)
    a[1:, 1] = 0.0
    return Estimate(seq, 10**12 + seq * 16_000_000, "right", a, None,
                    {f: FingerState(True, "ik", 1.0) for f in FINGERS}, hand_present=present)


def _drain(fd: int) -> bytes:
    """Everything readable on ``fd`` now (the driver reading glovedrv's lines)."""
    buf = b""
    while select.select([fd], [], [], 0)[0]:
        try:
            chunk = os.read(fd, 65536)
        except (BlockingIOError, OSError):
            break
        if not chunk:
            break
        buf += chunk
    return buf


def test_the_drivers_back_channel_on_a_created_pty_is_drained(tmp_path):
    link = tmp_path / "og"
    feedback = b"A0B0C0D0E0\nF120.00G0.05H0.50\n"
    with make_og_sink(f"opengloves:pty:{link}?rate=0", None) as sink:
        fd = os.open(link, os.O_RDWR | os.O_NONBLOCK | os.O_NOCTTY)
        try:
            written = 0
            for k in range(2000):  # ~60 kB of driver output, well past what a pty buffers
                try:
                    written += os.write(fd, feedback)
                except BlockingIOError:
                    pytest.fail(f"the driver's write blocked after {written} bytes: the back channel is not read")
                assert sink.send(est(0.3, k))
                _drain(fd)
            assert written == 2000 * len(feedback)
        finally:
            os.close(fd)
        assert sink.feedback_lines >= 3900 and sink.dropped == 0
        assert sink._writer.last_feedback in ("A0B0C0D0E0", "F120.00G0.05H0.50")


def test_a_lost_hand_releases_the_fingers_then_comes_back(tmp_path):
    path = tmp_path / "og.txt"
    with make_og_sink(f"opengloves:{path}?rate=10", None) as sink:  # estimates 16 ms apart
        assert sink.send(est(0.8, 0))
        assert sink.send(est(0.8, 1, present=False))  # a change is written whatever the rate cap
        assert not sink.send(est(0.8, 2, present=False))
        assert sink.send(est(0.8, 3))
    lines = path.read_text().splitlines()
    grip, lost, back = (driver_decode(ln, "v0.5.2") for ln in lines)
    assert grip[0].min() > 0.7 and lost[0].max() <= 1 / MAX and np.allclose(back[0], grip[0])
    assert not re.search(r"[ILM]", lines[1].split("P")[-1])  # no trigger button, grab or pinch while lost
    with make_og_sink(f"opengloves:{path}?rate=0&lost=hold", None) as hold:
        hold.send(est(0.8, 0))
        hold.send(replace(est(0.8, 1), hand_present=False))
    a, b = path.read_text().splitlines()[-2:]
    assert a == b


def test_the_drivers_back_channel_on_a_serial_port_is_discarded():
    master, slave = os.openpty()  # the driver holds the master side of this "serial port"
    os.set_blocking(master, False)
    try:
        with make_og_sink(f"opengloves:{os.ttyname(slave)}?rate=0", None) as sink:
            written = 0
            for k in range(2000):
                try:
                    written += os.write(master, b"F120.00G0.05H0.50\n")
                except BlockingIOError:
                    pytest.fail(f"the driver's write blocked after {written} bytes")
                assert sink.send(est(0.3, k))
                _drain(master)
    finally:
        os.close(master)
        os.close(slave)
