"""Hostile input: every bad value refused at the door with one short line (exit 2), never streamed.

Profiles with non-finite or absurd numbers, unbounded files (``/dev/zero``, FIFOs), image headers
claiming huge sizes, sink addresses that can never work, and 100 KB inputs quoted in messages.
"""

from __future__ import annotations

import dataclasses
import os
import struct
import threading
import time
import zlib

import cv2
import numpy as np
import pytest
import yaml
from test_daemon_doubles import FAST, ListSink, PipelineDouble, RaisingSink, SourceDouble, UdpCollector, run_daemon

from glovedrv.cli import main as cli
from glovedrv.errors import MAX_MESSAGE_CHARS, GlovedrvError, SinkError
from glovedrv.profile.io import builtin_profiles_dir

LONG = "A" * 100_000


def _one_line_exit_2(capsys, argv: list[str]) -> str:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err[:2000]
    return err


# ---------------------------------------------------------------- long inputs in messages


def test_a_100_kb_sink_url_is_cut_in_the_message_keeping_its_head_and_the_problem(capsys):
    err = _one_line_exit_2(capsys, ["run", "--no-control", "--sink", f"udp://127.0.0.1:9?{LONG}=1"])
    assert len(err) < MAX_MESSAGE_CHARS + 40, len(err)
    assert "--sink 'udp://127.0.0.1:9?AAA" in err and "unknown option" in err and "(allowed: format)" in err
    err = _one_line_exit_2(capsys, ["run", "--no-control", "--sink", f"{LONG}:x"])  # unknown scheme
    assert len(err) < MAX_MESSAGE_CHARS + 40 and "unknown sink scheme" in err, err


def test_every_domain_error_is_clipped_whatever_builds_it():
    for e in (SinkError(f"--sink {LONG!r}: bad"), GlovedrvError(LONG)):
        text = str(e)
        assert len(text) <= MAX_MESSAGE_CHARS and text.startswith(str(e.args[0])[:20])
    assert str(SinkError("short")) == "short"


# ---------------------------------------------------------------- profiles: every number finite and in range

PROFILES = builtin_profiles_dir()


def _hand_doc() -> dict:
    return yaml.safe_load((PROFILES / "default_right.yaml").read_text())


def _camera_doc() -> dict:
    return yaml.safe_load((PROFILES / "webcam_640x480.yaml").read_text())


def _set(doc: dict, dotted: str, value: object) -> dict:
    *head, last = dotted.split(".")
    node = doc
    for k in head:
        node = node.setdefault(k, {})
    node[last] = value
    return doc


NAN, INF = float("nan"), float("inf")
BAD_HAND = [
    ("limits_deg.index.pip", [NAN, 100.0], "limits_deg.index.pip"),
    ("limits_deg.index.pip", [0.0, INF], "limits_deg.index.pip"),
    ("limits_deg.thumb.ip", [0.0, 1e9], "limits_deg.thumb.ip"),
    ("synergies.mp_from_pip", [NAN, 0.018, 0.3], "synergies.mp_from_pip"),
    ("synergies.dip_per_pip", INF, "synergies.dip_per_pip"),
    ("abduction_narrowing.start_deg", NAN, "abduction_narrowing.start_deg"),
    ("fingers.index.lengths_mm.proximal", 1e38, "fingers.index.lengths_mm.proximal"),
    ("fingers.index.radii_mm.distal", NAN, "fingers.index.radii_mm.distal"),
    ("fingers.ring.base_mm", [0.0, 1e30, 0.0], "fingers.ring.base_mm"),
    ("fingers.thumb.base_splay_deg", INF, "fingers.thumb.base_splay_deg"),
    ("palm.outline_mm", [[1.0, 2.0]] * 3, "palm"),
    ("palm.outline_mm", [[0.0, 0.0], [10.0, 10.0], [20.0, 20.0], [30.0, 30.0]], "palm"),
    ("palm.outline_mm", [[float(i), float(i % 7)] for i in range(100_000)], "file is"),  # 2.4 MB: the byte limit
    ("palm.outline_mm", [[float(i % 90), float(i % 7)] for i in range(300)], "palm.outline_mm"),
    ("palm.thickness_mm", INF, "palm.thickness_mm"),
    ("anthropometry.hand_length_mm", 1e38, "anthropometry.hand_length_mm"),
    ("markers.aruco.side_mm", NAN, "markers.aruco.side_mm"),
    ("markers.tips.radius_mm", 1e9, "markers.tips.radius_mm"),
    ("temporal.filter.min_cutoff_hz", INF, "temporal.filter.min_cutoff_hz"),
    ("temporal.hold.half_life_s", NAN, "temporal.hold.half_life_s"),
    ("temporal.continuation.max_condition", INF, "temporal.continuation.max_condition"),
]


@pytest.mark.parametrize(("key", "value", "named"), BAD_HAND, ids=[f"{k}={str(v)[:20]}" for k, v, _ in BAD_HAND])
def test_hand_profiles_with_non_finite_or_absurd_numbers_are_refused(tmp_path, capsys, key, value, named):
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(_set(_hand_doc(), key, value)))
    t0 = time.monotonic()
    err = _one_line_exit_2(capsys, ["profile", "validate", str(f)])
    assert time.monotonic() - t0 < 5.0
    assert str(f) in err and f": {named}" in err, err


BAD_CAMERA = [
    ("resolution", [100_000, 100_000], "resolution[0]"),
    ("resolution", [1, 1], "resolution[0]"),
    ("distortion", [NAN, 0.0, 0.0, 0.0, 0.0], "distortion[0]"),
    ("distortion", [0.0, INF, 0.0, 0.0, 0.0], "distortion[1]"),
    ("distortion", [0.0, 0.0, 0.0], "(top level)"),
    ("fps", INF, "fps"),
    ("intrinsics.fx", NAN, "intrinsics.fx"),
    ("intrinsics.cx", 1e9, "(top level)"),
]


@pytest.mark.parametrize(("key", "value", "named"), BAD_CAMERA, ids=[f"{k}={v}" for k, v, _ in BAD_CAMERA])
def test_camera_profiles_with_absurd_resolution_or_non_finite_distortion_are_refused(tmp_path, capsys, key,
                                                                                    value, named):
    f = tmp_path / "cam.yaml"
    f.write_text(yaml.safe_dump(_set(_camera_doc(), key, value)))
    err = _one_line_exit_2(capsys, ["profile", "validate", "--kind", "camera", str(f)])
    assert f"{f}: {named}: " in err, err


def test_the_built_in_profiles_are_inside_every_range(hand, left_hand, camera):
    assert hand.palm and left_hand.palm and camera.width == 640  # loading them validated every range


# ---------------------------------------------------------------- bounded reads


@pytest.fixture()
def fifo(tmp_path):
    p = tmp_path / "profile.yaml"
    os.mkfifo(p)
    return p


@pytest.mark.parametrize("kind", ["hand", "camera"])
def test_dev_zero_as_a_profile_is_refused_at_once(capsys, kind):
    err = _one_line_exit_2(capsys, ["profile", "validate", "--kind", kind, "/dev/zero"])
    assert "/dev/zero" in err and "not a regular file" in err, err


def test_a_fifo_as_a_profile_is_refused_without_waiting_for_a_writer(capsys, fifo):
    err = _one_line_exit_2(capsys, ["profile", "validate", str(fifo)])
    assert str(fifo) in err and "FIFO" in err, err


def test_a_profile_over_the_limit_is_refused_before_parsing(tmp_path, capsys):
    from glovedrv.profile.io import MAX_PROFILE_BYTES

    f = tmp_path / "big.yaml"
    f.write_text("description: '" + "x" * MAX_PROFILE_BYTES + "'\n")
    err = _one_line_exit_2(capsys, ["profile", "validate", str(f)])
    assert "limit" in err


@pytest.mark.parametrize("name", ["/dev/zero", "fifo"])
def test_poses_and_motions_are_read_through_the_same_bound(tmp_path, fifo, name):
    from glovedrv.errors import ProfileError
    from glovedrv.pose import load_pose
    from glovedrv.render.motion import load_motion

    path = str(fifo) if name == "fifo" else name
    with pytest.raises(ProfileError, match="not a regular file"):
        load_pose(path)
    with pytest.raises(ProfileError, match=f"{path}: .*(not a regular file|not found)"):
        load_motion(path)


def test_read_bounded_counts_what_arrives_not_what_stat_says(tmp_path):
    """/proc files report size 0; a bound on st_size alone would read them whole."""
    from glovedrv.bounded import read_bounded

    f = tmp_path / "x"
    f.write_bytes(b"y" * 100)
    assert read_bounded(f, 100, ValueError) == b"y" * 100
    with pytest.raises(ValueError, match="limit"):
        read_bounded(f, 99, ValueError)
    with pytest.raises(ValueError, match="limit"):
        read_bounded("/proc/self/maps", 10, ValueError)


def test_control_switch_to_dev_zero_is_refused_by_the_reloader(fifo):
    from glovedrv.cli.cmd_run import load_profiles
    from glovedrv.errors import ProfileError

    for camera in ("/dev/zero", str(fifo)):
        with pytest.raises(ProfileError, match="not a regular file"):
            load_profiles("default_right", camera)


# ---------------------------------------------------------------- the sink boundary: nothing non-finite goes out


class _NanOnOddFrames(PipelineDouble):
    def process(self, frame):
        est = super().process(frame)
        if frame.seq % 2:
            a = est.angles_deg.copy()
            a[1, 2] = np.nan  # index PIP
            return dataclasses.replace(est, angles_deg=a)
        return est


def test_a_non_finite_estimate_never_reaches_a_sink_and_is_counted_as_a_fault():
    from glovedrv.sinks.udp import UdpSink

    with UdpCollector() as col:
        sinks = [ListSink(), UdpSink(f"udp://127.0.0.1:{col.port}?format=json")]
        pipe = _NanOnOddFrames()
        # each frame once the list sink has every finite (even) estimate before it: none lost to a slow worker
        d = run_daemon(SourceDouble(n=20, fps=400.0, lockstep=lambda seq: len(sinks[0].got) >= (seq + 1) // 2),
                       pipe, sinks)
        odd = sum(1 for s in pipe.processed if s % 2)
        assert odd > 0
        st = d.status()["sinks"]
        assert [s["nonfinite"] for s in st] == [odd, odd], st
        assert sinks[0].got and all(np.isfinite(e.angles_deg).all() for e in sinks[0].got)
        assert col.wait_for(st[1]["sent"], timeout_s=30)
        assert "NaN" not in b"".join(p for _t, p in col.packets).decode()
        assert all(e.seq % 2 == 0 for e in sinks[0].got)


def test_estimate_problem_names_each_non_finite_part():
    from glovedrv.daemon.sinkworker import estimate_problem
    from glovedrv.pose import WristPose
    from glovedrv.types import FingerState

    good = PipelineDouble().process(next(iter(_frames(1))))
    assert estimate_problem(good) is None
    bad_wrist = dataclasses.replace(good, wrist=WristPose((0.0, float("inf"), 300.0), (0.0, 0.0, 0.0)))
    assert "wrist" in estimate_problem(bad_wrist)
    fingers = {**good.fingers, "ring": FingerState(True, "ik", float("nan"))}
    assert "confidence" in estimate_problem(dataclasses.replace(good, fingers=fingers))
    assert "shape" in estimate_problem(dataclasses.replace(good, angles_deg=np.zeros((5, 3))))


def _frames(n):
    src = SourceDouble(n=n, fps=1000.0)
    src.open()
    while (f := src.read(1.0)) is not None:
        yield f


# ---------------------------------------------------------------- sink status: "sent" is what was written


def test_a_hid_fifo_without_a_reader_reports_drops_not_sends(tmp_path):
    from glovedrv.daemon.sinkworker import SinkWorker
    from glovedrv.sinks.hid.sink import HidSink

    os.mkfifo(tmp_path / "hid.fifo")
    delivered = threading.Semaphore(0)

    class Witnessed(HidSink):
        def send(self, estimate):
            try:
                super().send(estimate)
            finally:
                delivered.release()

    w = SinkWorker(Witnessed(f"hid:file:{tmp_path / 'hid.fifo'}"))
    w.start()
    try:
        for f in _frames(10):
            w.submit(PipelineDouble().process(f))
            assert delivered.acquire(timeout=5)  # one at a time: none is lost to latest-wins
    finally:
        w.stop()
    st = w.status()
    assert st["sent"] == 0 and st["sink_dropped"] == 10 and st["dropped"] == 10, st
    assert st["state"] in ("ok", "closed") and st["failures"] == 0  # no reader is not a failure


def test_a_hid_fifo_with_a_reader_counts_every_report_as_sent(tmp_path):
    from glovedrv.daemon.sinkworker import SinkWorker
    from glovedrv.sinks.hid.report import REPORT_SIZE
    from glovedrv.sinks.hid.sink import HidSink

    path = tmp_path / "hid.fifo"
    os.mkfifo(path)
    reader = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        w = SinkWorker(HidSink(f"hid:file:{path}"))
        w.start()
        for f in _frames(5):
            w.submit(PipelineDouble().process(f))
        w.stop()  # flushes what is pending, then closes
        st = w.status()
        got = os.read(reader, 1 << 16)
    finally:
        os.close(reader)
    assert st["sink_dropped"] == 0 and st["sent"] == len(got) // REPORT_SIZE > 0, st


# ---------------------------------------------------------------- images: the header is checked before decoding


def _png_claiming(width: int, height: int, *, real_rows: bool = False) -> bytes:
    """A grey PNG whose header says width x height; ``real_rows``: with the whole (all-zero) image data, a
    decompression bomb of about 1 MB per 10^9 pixels, else with a token IDAT."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    if real_rows:
        z = zlib.compressobj(9)
        row = b"\0" * (width + 1)
        idat = b"".join(z.compress(row) for _ in range(height)) + z.flush()
    else:
        idat = zlib.compress(b"\0" * 64)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def _estimate_refuses(tmp_path, capsys, name: str, data: bytes, says: str) -> None:
    f = tmp_path / name
    f.write_bytes(data)
    t0 = time.monotonic()
    err = _one_line_exit_2(capsys, ["estimate", "--camera", "webcam_640x480", str(f)])
    assert time.monotonic() - t0 < 30 and str(f) in err and says in err, err
    assert capsys.readouterr().out == ""  # no estimate printed


def test_a_png_header_claiming_60000_square_is_refused_before_decoding(tmp_path, capsys):
    _estimate_refuses(tmp_path, capsys, "huge.png", _png_claiming(60000, 60000), "60000x60000")


def test_a_decompression_bomb_is_never_decoded(tmp_path, capsys):
    bomb = _png_claiming(20000, 20000, real_rows=True)
    assert len(bomb) < 2_000_000  # 400 megapixels in about a megabyte
    _estimate_refuses(tmp_path, capsys, "bomb.png", bomb, "20000x20000")


@pytest.mark.parametrize("size", [(1, 1), (320, 240), (640, 481)])
def test_a_frame_of_the_wrong_size_is_refused_not_estimated(tmp_path, capsys, size):
    ok, png = cv2.imencode(".png", np.zeros((size[1], size[0], 3), np.uint8))
    assert ok
    _estimate_refuses(tmp_path, capsys, "small.png", png.tobytes(), f"frame is {size[0]}x{size[1]}, the camera")


def test_an_image_folder_skips_bombs_and_wrong_sizes_and_plays_the_rest(tmp_path, camera):
    from glovedrv.capture.images import ImageFolderSource

    (tmp_path / "a_bomb.png").write_bytes(_png_claiming(20000, 20000))
    (tmp_path / "b_tiny.png").write_bytes(cv2.imencode(".png", np.zeros((1, 1, 3), np.uint8))[1].tobytes())
    (tmp_path / "c_zero.png").write_bytes(b"")
    os.mkfifo(tmp_path / "d_fifo.png")
    cv2.imwrite(str(tmp_path / "e_good.png"), np.zeros((camera.height, camera.width, 3), np.uint8))
    with ImageFolderSource(tmp_path, camera) as src:
        frames = []
        while (f := src.read()) is not None:
            frames.append(f.name)
    assert frames == ["e_good.png"] and src.skipped == 3  # the FIFO is not listed as a frame at all


@pytest.mark.parametrize("ext", [".png", ".jpg", ".bmp"])
def test_header_size_reads_what_opencv_writes(ext):
    from glovedrv.capture.images import header_size

    ok, data = cv2.imencode(ext, np.zeros((37, 53, 3), np.uint8))
    assert ok and header_size(data.tobytes()) == (53, 37)
    assert header_size(data.tobytes()[:5]) is None


# ---------------------------------------------------------------- sinks that can never work


@pytest.mark.parametrize("url, says", [
    ("udp://999.1.1.1:9301", "not an IPv4 address"),
    ("udp://256.0.0.1:9301", "not an IPv4 address"),
    ("osc://no-such-host.invalid:9000", "cannot resolve host"),
    ("udp://no-such-host.invalid:9301?format=json", "cannot resolve host"),
    ("hid:file:{tmp}/missing/x.bin", "does not exist"),
    ("console:{tmp}/missing/view.txt", "does not exist"),
    ("opengloves:{tmp}/missing/tty", "does not exist"),
    ("opengloves:pty:{tmp}/missing/link", "does not exist"),
])
def test_a_sink_that_can_never_work_is_refused_at_start(tmp_path, capsys, url, says):
    err = _one_line_exit_2(capsys, ["run", "--pipeline", "truth", "--no-control", "--sink",
                                    url.format(tmp=tmp_path)])
    assert "--sink '" in err and says in err, err


def test_when_every_sink_has_failed_long_enough_the_daemon_stops_loudly(caplog):
    from glovedrv.daemon import Daemon, DaemonConfig

    sinks = [RaisingSink(name="a"), RaisingSink(name="b")]
    d = Daemon(SourceDouble(n=None, fps=200.0), PipelineDouble(), sinks,
               config=DaemonConfig(stats_interval_s=0, sink_policy=FAST, sinks_failed_exit_s=0.3, duration_s=30))
    with d:
        reason = d.run()
    assert reason == "sinks failed"
    assert "every sink has failed for over 0.3 s" in caplog.text and "a: send: SinkError" in caplog.text


def test_one_healthy_sink_keeps_the_daemon_running():
    d = run_daemon(SourceDouble(n=None, fps=200.0), PipelineDouble(), [RaisingSink(), ListSink()],
                   sinks_failed_exit_s=0.05, frames=60)
    assert d.stop_reason == "frames"


def test_glovedrv_run_ends_with_status_1_when_its_only_sink_keeps_failing(caplog):
    assert cli.main(["run", "--source", "synthetic", "--pipeline", "truth", "--no-control", "--render-in-process",
                     "--stats-interval", "0",
                     "--warm-up", "0", "--sinks-failed-exit", "0.5", "--sink", "console:/dev/full"]) == 1
    assert "every sink has failed for over 0.5 s" in caplog.text
