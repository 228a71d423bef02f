"""`synthetic:hand_away`: the hand leaves the view and returns; every sink says "lost", then "back".

One daemon run streams the motion to all sink kinds at once; each is decoded by its
consumer (glovedrv.client, python-osc, the HID report decoder, the OpenGloves driver's
reading of a line). "Lost" must come with the first frame whose age since the marker
was last seen exceeds the profile's hold time (``temporal.hold.no_hand_after_s``).
"""

from __future__ import annotations

import numpy as np
import pytest
from stream_helpers import collecting
from test_sinks_net_osc import OscReceiver
from test_sinks_vmc import VmcReceiver

from glovedrv.cli.main import main
from glovedrv.client import Receiver
from glovedrv.profile import load_hand_profile
from glovedrv.render.motion import load_motion
from glovedrv.sinks.hid.report import REPORT_SIZE, decode_report
from glovedrv.sinks.opengloves import decode_alpha


def transitions(states: list[bool]) -> list[bool]:
    out: list[bool] = []
    for s in states:
        if not out or out[-1] != s:
            out.append(s)
    return out


@pytest.fixture(scope="module")
def hand_away_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hand_away")
    hid_path, og_path = tmp / "hid.bin", tmp / "og.txt"
    with Receiver(port=0) as rx, OscReceiver() as osc, VmcReceiver() as vmc, collecting(rx) as got:
        rc = main(["run", "--source", "synthetic:hand_away", "--no-loop", "--no-realtime", "--no-control",
                   "--stats-interval", "0",
                   "--warm-up", "0", "--sink", f"udp://127.0.0.1:{rx.port}",
                   "--sink", f"osc://127.0.0.1:{osc.port}?map=both&rate=0",
                   "--sink", f"vmc://127.0.0.1:{vmc.port}?rate=0",
                   "--sink", f"hid:file:{hid_path}", "--sink", f"opengloves:{og_path}?rate=0"])
        n = len(got)
        sent_ok = osc.wait_for("/glovedrv/seq")
        osc_msgs, vmc_msgs = list(osc.got), list(vmc.got)
    assert rc == 0 and sent_ok and n > 0
    return {"udp": got, "osc": osc_msgs, "vmc": vmc_msgs, "hid": hid_path.read_bytes(),
            "og": og_path.read_text().splitlines()}


def test_the_motion_leaves_the_view_and_returns():
    m = load_motion("hand_away")
    _, pos, _ = m.sample(np.array([0.0, 1.5, m.duration_s]))
    assert abs(pos[0, 0]) < 1 and pos[1, 0] > 500 and abs(pos[2, 0]) < 1


def test_udp_says_lost_after_the_hold_time_then_back(hand_away_run):
    pk = hand_away_run["udp"]
    hold_s = load_hand_profile("default_right").temporal.hold.no_hand_after_s
    fps = load_motion("hand_away").fps
    assert transitions([d.hand_present for d in pk]) == [True, False, True]
    lost = next(i for i, d in enumerate(pk) if not d.hand_present)
    seen = max(i for i in range(lost) if pk[i].wrist is not None)
    # every frame in between is held, the first one past the hold time is "lost" (frame time = seq / fps)
    assert all((pk[i].seq - pk[seen].seq) / fps <= hold_s + 1e-9 for i in range(seen + 1, lost))
    assert (pk[lost].seq - pk[seen].seq) / fps > hold_s - 1e-6  # (15 frames at 30 fps is 0.5 s, give or take float)
    assert all(pk[i].fingers["index"].source == "hold" for i in range(seen + 1, lost))
    back = next(i for i in range(lost, len(pk)) if pk[i].hand_present)
    assert pk[back].wrist is not None  # back with the first frame that sees the marker
    hand_away_run["lost_seq"] = pk[lost].seq


def test_osc_address_and_avatar_bool(hand_away_run):
    seq, by_seq = None, {}
    for addr, args in hand_away_run["osc"]:
        if addr == "/glovedrv/seq":
            seq = args[0]
        elif addr == "/glovedrv/hand_present":
            by_seq[seq] = args[0]
    assert transitions(list(by_seq.values())) == [True, False, True]
    first_lost = next(s for s, v in by_seq.items() if not v)
    if "lost_seq" in hand_away_run:
        assert first_lost == hand_away_run["lost_seq"]
    avatar = [args[0] for a, args in hand_away_run["osc"] if a == "/avatar/parameters/RightHandPresent"]
    assert transitions(avatar) == [True, False, True]


def test_vmc_stops_the_bones_while_lost(hand_away_run):
    bundles: list[tuple[int, int]] = []  # (tracking status, bones)
    for addr, args in hand_away_run["vmc"]:
        if addr == "/VMC/Ext/OK":
            bundles.append((args[3], 0))
        elif addr == "/VMC/Ext/Bone/Pos":
            bundles[-1] = (bundles[-1][0], bundles[-1][1] + 1)
    assert transitions([b[0] == 1 for b in bundles]) == [True, False, True]
    assert {bones for status, bones in bundles if status == 0} == {0}
    assert {bones for status, bones in bundles if status == 1} == {15}


def test_hid_present_bit(hand_away_run):
    raw = hand_away_run["hid"]
    assert raw and len(raw) % REPORT_SIZE == 0
    reports = [decode_report(raw[k:k + REPORT_SIZE]) for k in range(0, len(raw), REPORT_SIZE)]
    assert transitions([r.hand_present for r in reports]) == [True, False, True]


def test_opengloves_releases_the_hand_while_lost(hand_away_run):
    lines = [decode_alpha(ln) for ln in hand_away_run["og"]]
    released = [max(d["curl"]) <= 1 / 4095 and not d["buttons"] for d in lines]
    assert transitions([not r for r in released]) == [True, False, True]
