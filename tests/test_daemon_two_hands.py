"""Two hands in one daemon: `glovedrv run --source synthetic:two_hands --profile default_right
--profile default_left` streams both hands to every sink kind, each decoded by its consumer
(glovedrv.client, python-osc, the HID report decoder, the OpenGloves driver's reading of a line).

In the first second of the motion the right hand is open and the left one a loose fist, so
each hand's estimate is checked against its own pose, not merely for its label.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from stream_helpers import collecting
from test_daemon_doubles import ListSink, PipelineDouble, SourceDouble, run_daemon
from test_sinks_net_osc import OscReceiver
from test_sinks_vmc import VmcReceiver

from glovedrv.capture.two_hands import side_motion
from glovedrv.cli.main import main
from glovedrv.client import Receiver
from glovedrv.daemon.slot import LatestSlot
from glovedrv.profile import load_hand_profile
from glovedrv.render.motion import list_motions
from glovedrv.sinks.hid.report import REPORT_SIZE, decode_report
from glovedrv.sinks.opengloves import decode_alpha

FRAMES = 12  # 0.4 s of the motion: right open, left closed
INDEX_PIP = (1, 2)  # (finger row, joint column) of the index PIP in an angles (5, 4) array


def two_hand_run(tmp, *extra: str, frames: int = FRAMES, pipeline: str = "estimator") -> dict:
    hid_r, hid_l, hid_both = tmp / "hid_r.bin", tmp / "hid_l.bin", tmp / "hid_both.bin"
    og_r, og_l = tmp / "og_r.txt", tmp / "og_l.txt"
    with Receiver(port=0) as rx, OscReceiver() as osc, VmcReceiver() as vmc, collecting(rx) as got:
        rc = main(["run", "--source", "synthetic:two_hands", "--profile", "default_right", "--profile", "default_left",
                   "--pipeline", pipeline, "--frames", str(frames), "--no-realtime", "--no-control",
                   "--stats-interval", "0", "--warm-up", "0", *extra,
                   "--sink", f"udp://127.0.0.1:{rx.port}",
                   "--sink", f"osc://127.0.0.1:{osc.port}?map=both&rate=0",
                   "--sink", f"vmc://127.0.0.1:{vmc.port}?rate=0",
                   "--sink", f"hid:file:{hid_r}?hand=right", "--sink", f"hid:file:{hid_l}?hand=left",
                   "--sink", f"hid:file:{hid_both}",
                   "--sink", f"opengloves:{og_r}?rate=0&hand=right", "--sink", f"opengloves:{og_l}?rate=0&hand=left"])
        sent_ok = osc.wait_for("/avatar/parameters/LeftHandPresent") and vmc.wait_bundles(1)
        osc_msgs, vmc_msgs = list(osc.got), list(vmc.got)
    assert rc == 0 and sent_ok
    hid = {k: p.read_bytes() for k, p in (("right", hid_r), ("left", hid_l), ("both", hid_both))}
    return {"udp": got, "osc": osc_msgs, "vmc": vmc_msgs, "hid": hid,
            "og": {"right": og_r.read_text().splitlines(), "left": og_l.read_text().splitlines()}}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return two_hand_run(tmp_path_factory.mktemp("two_hands"))


def truth_pip_deg(side: str, seq: int) -> float:
    m = side_motion("two_hands", side, load_hand_profile(f"default_{side}"))
    return float(m.pose_at(seq / m.fps).angles_deg[INDEX_PIP])


def reports(raw: bytes) -> list:
    assert raw and len(raw) % REPORT_SIZE == 0
    return [decode_report(raw[k:k + REPORT_SIZE]) for k in range(0, len(raw), REPORT_SIZE)]


def test_the_motion_shows_two_hands_in_opposite_phase():
    r, left = side_motion("two_hands", "right"), side_motion("two_hands", "left")
    assert r.hand == "right" and left.hand == "left" and r.fps == left.fps
    assert truth_pip_deg("right", 0) < 20 < 60 < truth_pip_deg("left", 0)
    assert r.pose_at(0).wrist.position_mm[0] > 50 > -50 > left.pose_at(0).wrist.position_mm[0]
    assert not {n for n in list_motions() if n.startswith("two_hands")}  # not one-hand motions


def test_the_default_profiles_have_different_marker_ids():
    assert load_hand_profile("default_right").markers.aruco.id == 0
    assert load_hand_profile("default_left").markers.aruco.id == 1


def test_udp_carries_both_hands_each_estimated_from_its_own_marker(run):
    by_hand = {h: [d for d in run["udp"] if d.hand == h] for h in ("right", "left")}
    for side, pk in by_hand.items():
        assert len(pk) >= FRAMES - 2, side  # UDP on loopback: nearly every frame of each hand
        assert all(d.hand_present for d in pk) and sum(d.wrist is not None for d in pk) >= len(pk) - 2
    # each hand's estimate follows its own pose: right open, left closed
    for side, other in (("right", "left"), ("left", "right")):
        errs = [(abs(d.angles_deg[INDEX_PIP] - truth_pip_deg(side, d.seq)),
                 abs(d.angles_deg[INDEX_PIP] - truth_pip_deg(other, d.seq))) for d in by_hand[side]]
        own, wrong = np.median(errs, axis=0)
        assert own < 15 and wrong > 40, (side, own, wrong)
    xs = {s: np.median([d.wrist.position_mm[0] for d in pk if d.wrist is not None]) for s, pk in by_hand.items()}
    assert xs["right"] > 50 and xs["left"] < -50  # each marker where its hand is


def test_osc_sends_left_and_right_avatar_parameters(run):
    curl = {side: [args[0] for a, args in run["osc"] if a == f"/avatar/parameters/{side}IndexCurl"]
            for side in ("Right", "Left")}
    assert len(curl["Right"]) >= FRAMES - 2 and len(curl["Left"]) >= FRAMES - 2
    assert np.median(curl["Right"]) + 0.3 < np.median(curl["Left"]), curl  # open right, closed left
    present = {a for a, args in run["osc"] if a.endswith("HandPresent") and args[0] is True}
    assert present == {"/avatar/parameters/RightHandPresent", "/avatar/parameters/LeftHandPresent"}
    assert {args[0] for a, args in run["osc"] if a == "/glovedrv/hand"} == {"right", "left"}


def test_vmc_sends_left_and_right_finger_bones(run):
    bones = {args[0] for a, args in run["vmc"] if a == "/VMC/Ext/Bone/Pos"}
    assert {b for b in bones if b.startswith("Right")} and {b for b in bones if b.startswith("Left")}
    assert "RightIndexIntermediate" in bones and "LeftIndexIntermediate" in bones


def test_hid_one_device_per_hand_or_both_on_one(run):
    right, left, both = (reports(run["hid"][k]) for k in ("right", "left", "both"))
    assert {r.hand for r in right} == {"right"} and {r.hand for r in left} == {"left"}
    assert len(right) >= FRAMES - 2 and len(left) >= FRAMES - 2
    assert {r.hand for r in both} == {"right", "left"}  # the left-hand bit tells them apart
    assert np.median([r.angles_deg[INDEX_PIP] for r in right]) + 30 < np.median([r.angles_deg[INDEX_PIP] for r in left])


def test_opengloves_one_glove_per_hand(run):
    curl = {s: np.median([decode_alpha(ln)["curl"][1] for ln in lines]) for s, lines in run["og"].items()}
    assert len(run["og"]["right"]) >= FRAMES - 2 and len(run["og"]["left"]) >= FRAMES - 2
    assert curl["right"] + 0.3 < curl["left"], curl  # open right glove, closed left glove


def test_truth_pipeline_echoes_each_hands_truth(tmp_path):
    got = two_hand_run(tmp_path, frames=6, pipeline="truth")["udp"]
    for d in got:
        assert abs(d.angles_deg[INDEX_PIP] - truth_pip_deg(d.hand, d.seq)) < 0.5
    assert {d.hand for d in got} == {"right", "left"}


@pytest.mark.parametrize("profiles, message", [
    (["default_right", "default_right"], "both right hands"),
    (["default_right", "default_left", "default_left"], "got 3"),
])
def test_bad_hand_sets_exit_2_with_one_line(profiles, message, capsys):
    args = ["run", "--source", "synthetic:two_hands", "--frames", "1", "--no-control", "--sink", "none"]
    for p in profiles:
        args += ["--profile", p]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_two_hands_with_one_marker_id_exit_2_naming_the_key(tmp_path, capsys):
    data = load_hand_profile("default_left").model_dump(mode="json")
    data["markers"]["aruco"]["id"] = 0
    data["name"] = "left_id0"
    import yaml

    p = tmp_path / "left_id0.yaml"
    p.write_text(yaml.safe_dump(data))
    rc = main(["run", "--source", "synthetic:two_hands", "--profile", "default_right", "--profile", str(p),
               "--frames", "1", "--no-control", "--sink", "none"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "markers.aruco.id" in err[0] and "left_id0" in err[0]


def test_a_left_profile_without_a_marker_id_gets_1_and_a_right_one_0():
    for side, want in (("right", 0), ("left", 1)):
        data = load_hand_profile(f"default_{side}").model_dump(mode="json")
        del data["markers"]["aruco"]["id"]
        from glovedrv.profile.models import HandProfile

        assert HandProfile.model_validate(data).markers.aruco.id == want


def test_the_sink_slot_keeps_each_keys_newest_item():
    slot: LatestSlot[str] = LatestSlot()
    slot.put("r1", "right")
    slot.put("l1", "left")
    slot.put("r2", "right")  # replaces r1 (a drop), and goes after l1
    assert slot.dropped == 1 and len(slot) == 2
    assert [slot.take(0), slot.take(0), slot.take(0)] == ["l1", "r2", None]


class LeftDouble(PipelineDouble):
    """The pipeline double, estimating a left hand."""

    def process(self, frame):
        return dataclasses.replace(super().process(frame), hand="left")


def test_each_hands_pipeline_runs_per_frame_and_one_raising_does_not_stop_the_other():
    right, left, sink = PipelineDouble(raise_on={3, 4, 5}), LeftDouble(), ListSink()
    # each frame once the sink has both hands' estimates of every frame before it (the right one has none for
    # 3, 4, 5): nothing is dropped on the way, however loaded the machine
    src = SourceDouble(n=12, fps=100, lockstep=lambda seq: len(sink.got) >= 2 * seq - len({3, 4, 5} & {*range(seq)}))
    d = run_daemon(src, [right, left], [sink], pipeline_reset_after=3)
    seqs = {h: {e.seq for e in sink.got if e.hand == h} for h in ("right", "left")}
    # every frame processed went through both pipelines (the right one raising on 3, 4, 5)
    assert len(left.processed) == d.processed and set(right.processed) == set(left.processed) - {3, 4, 5}
    # the sink got both hands (a worker busy on a loaded machine keeps only each hand's newest estimate)
    assert seqs["left"] <= set(left.processed) and seqs["right"] <= set(right.processed)
    assert len(seqs["left"]) >= d.processed - 3 and len(seqs["right"]) >= len(right.processed) - 3
    assert d.pipeline_errors == 3 and right.resets == 1 and left.resets == 0
    assert right.closed and left.closed
    assert "left.double" in d.status()["pipeline"]["stages_ms"]
