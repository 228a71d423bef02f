"""examples/print_angles.py against a loopback stream from the UDP sink."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from glovedrv.joints import FINGERS
from glovedrv.sinks.udp import UdpSink
from glovedrv.types import Estimate, FingerState

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "print_angles.py"


def test_print_angles_prints_every_frame_and_a_summary():
    p = subprocess.Popen([sys.executable, str(EXAMPLE), "--port", "0", "--count", "4"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        first = p.stdout.readline()  # the example has bound its socket when it says so
        assert first.startswith("listening on 127.0.0.1:"), first + p.stderr.read()
        port = int(first.strip().rsplit(":", 1)[1])
        a = np.arange(20, dtype=float).reshape(5, 4)
        fingers = {f: FingerState(f == "index", "ik", 1.0) for f in FINGERS}
        with UdpSink(f"udp://127.0.0.1:{port}") as sink:
            for seq in (10, 11, 12):
                sink.send(Estimate(seq, 1000 + seq, "left", a + seq, None, fingers))
            sink.send(replace(Estimate(13, 1013, "left", a, None, fingers), hand_present=False))
        out, err = p.communicate(timeout=30)
    finally:
        p.kill()
    assert p.returncode == 0, err
    *frames, summary = out.splitlines()
    assert len(frames) == 4 and frames[0].split()[:2] == ["10", "left"]
    assert "index*  14.0  15.0  16.0  17.0" in frames[0]  # index row of frame 10: 4..7 + 10, tip seen
    assert "thumb   10.0  11.0  12.0  13.0" in frames[0]
    assert frames[2].split()[0] == "12" and frames[3].endswith("hand lost")
    assert summary.startswith("received 4, lost 0")
