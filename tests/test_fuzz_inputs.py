"""Property-based fuzzing of every parser that takes outside input.

Each property: whatever the input, the parser returns a valid value or raises its one
documented error (TableError, ProfileError, PacketError / ValueError); a running daemon
answers every control line with an error object and stays up. Profile and pose files
are fuzzed in tests/test_fuzz_core_parsers.py. ``EXECUTIONS`` counts the examples run;
``pytest -s`` prints it at the end of the module (docs/reliability.md quotes it);
``GLOVEDRV_FUZZ_SCALE=N`` multiplies every example budget for a long offline run.
"""

from __future__ import annotations

import io
import json
import math
import os
import socket
import struct
import threading
import time
import zipfile
from collections import Counter

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_daemon_doubles import PipelineDouble, SourceDouble, angles_for
from test_estimation_tables import make_set

from glovedrv.cli.cmd_listen import short_line
from glovedrv.client import StreamStats, decode_datagram
from glovedrv.daemon import Daemon, DaemonConfig, request, socket_path
from glovedrv.errors import ProfileError, TableError
from glovedrv.estimation.tables import arrays_path, load_tables, save_tables
from glovedrv.hookspecs import ComponentContext
from glovedrv.joints import FINGERS
from glovedrv.render.motion import motion_from_dict
from glovedrv.sinks.hid.report import REPORT_SIZE, decode_report, pack_report
from glovedrv.sinks.opengloves import decode_alpha
from glovedrv.sinks.protocol import PACKET_SIZE, PacketError, decode, encode

EXECUTIONS: Counter[str] = Counter()
SCALE = max(1, int(os.environ.get("GLOVEDRV_FUZZ_SCALE", "1")))  # e.g. 25 for a long offline run
_HC = [HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
FAST = settings(max_examples=100 * SCALE, deadline=None, suppress_health_check=_HC)
MEDIUM = settings(max_examples=50 * SCALE, deadline=None, suppress_health_check=_HC)
SLOW = settings(max_examples=40 * SCALE, deadline=None, suppress_health_check=_HC)

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=True) | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=10), inner, max_size=5),
    max_leaves=12)


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print("\nfuzz executions:", dict(EXECUTIONS), "total", sum(EXECUTIONS.values()))


def _estimate(seq: int = 3):
    return PipelineDouble().process(_frame(seq))


def _frame(seq: int):
    from glovedrv.types import Frame

    return Frame(np.zeros((4, 4, 3), np.uint8), seq, time.monotonic_ns(), "fuzz", truth={"angles": angles_for(seq)})


# ------------------------------------------------------------------ the UDP packet and `glovedrv listen`

GOOD_PACKET = encode(_estimate(), counter=7, sender_latency_us=120)


def _listen_consumes(data: bytes) -> None:
    """What `glovedrv listen` does with one datagram: parse, account, print; ValueError = counted as bad."""
    try:
        d = decode_datagram(data, "auto")
    except ValueError:
        return
    StreamStats().add(d, time.monotonic_ns())
    short_line(d, 1.0)
    json.dumps(d.to_json_dict())


@FAST
@given(st.binary(max_size=400))
def test_packet_decoder_on_random_bytes(data):
    EXECUTIONS["udp decode random"] += 1
    try:
        p = decode(data)
    except PacketError:
        return
    assert len(data) == PACKET_SIZE and p.angles_deg.shape == (5, 4)
    _listen_consumes(data)


@FAST
@given(st.lists(st.tuples(st.integers(0, PACKET_SIZE - 1), st.integers(0, 255)), min_size=1, max_size=12))
def test_packet_decoder_on_mutated_packets(flips):
    EXECUTIONS["udp decode mutated"] += 1
    b = bytearray(GOOD_PACKET)
    for i, v in flips:
        b[i] = v
    try:
        p = decode(bytes(b))
    except PacketError:
        return
    assert set(p.fingers) == set(FINGERS)
    _listen_consumes(bytes(b))


@FAST
@given(json_values)
def test_listen_json_datagrams_never_crash_the_consumer(obj):
    EXECUTIONS["listen json"] += 1
    _listen_consumes(json.dumps(obj).encode())


@FAST
@given(st.dictionaries(st.sampled_from(["seq", "angles_deg", "fingers", "hand", "t", "timestamp_ns", "packet",
                                        "wrist", "hand_present"]), json_values, max_size=9))
def test_listen_estimate_shaped_json_never_crashes_the_consumer(obj):
    EXECUTIONS["listen estimate-shaped json"] += 1
    base = json.loads(json.dumps(_estimate().to_json_dict()))
    base.update(obj)
    _listen_consumes(json.dumps(base).encode())


# ------------------------------------------------------------------ HID report, OpenGloves line

@FAST
@given(st.binary(min_size=REPORT_SIZE, max_size=REPORT_SIZE) | st.binary(max_size=100))
def test_hid_report_decoder(data):
    EXECUTIONS["hid report"] += 1
    try:
        r = decode_report(data)
    except ValueError:
        return
    assert r.angles_deg.shape == (5, 4) and all(math.isfinite(x) for x in r.angles_deg.ravel())


@MEDIUM
@given(st.text(max_size=200) | st.from_regex(r"(\(?[A-Z]{1,3}\)?[0-9]{0,6}){0,20}", fullmatch=True))
def test_opengloves_alpha_line_parser(line):
    EXECUTIONS["opengloves alpha"] += 1
    try:
        out = decode_alpha(line)
    except ValueError:  # e.g. an int of more than 4300 digits
        return
    assert len(out["curl"]) == 5 and len(out["joints"]) == 5


# ------------------------------------------------------------------ motion files

@FAST
@given(json_values)
def test_motion_parser_on_random_documents(doc):
    EXECUTIONS["motion random"] += 1
    try:
        motion_from_dict(doc, "fuzz.yaml")
    except ProfileError as e:
        assert "fuzz.yaml" in str(e)


int64 = st.integers(-2**63, 2**63 - 1)
small_json = st.recursive(st.none() | st.booleans() | int64 | st.floats(allow_nan=True) | st.text(max_size=12),
                          lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=10), inner,
                                                                                      max_size=5), max_leaves=12)


def test_motion_number_beyond_int64_is_a_profile_error():
    with pytest.raises(ProfileError):
        motion_from_dict({"name": "x", "keyframes": [{"t": -(2**63) - 1}]}, "fuzz.yaml")


keyframe = st.fixed_dictionaries({"t": st.floats(-1, 1e6) | small_json}, optional={
    "pose": st.sampled_from(["open", "fist", "relaxed"]) | small_json,
    "grasp": st.fixed_dictionaries({"pip": st.floats(-1e3, 1e3) | small_json}) | small_json,
    "wrist": st.fixed_dictionaries({}, optional={"position_mm": st.lists(st.floats(), min_size=3, max_size=3),
                                                 "rotation_deg": small_json}) | small_json})


@MEDIUM
@given(st.fixed_dictionaries({"name": st.text(min_size=1, max_size=8), "keyframes": st.lists(keyframe, max_size=5)},
                             optional={"fps": small_json | st.floats(0, 1e9), "interpolation": small_json,
                                       "hand": small_json, "loop": small_json}))
def test_motion_parser_on_motion_shaped_documents(doc):
    EXECUTIONS["motion shaped"] += 1
    try:
        m = motion_from_dict(doc, "fuzz.yaml")
    except ProfileError as e:
        assert "fuzz.yaml" in str(e)
        return
    a, pos, rot = m.sample(np.linspace(0.0, m.duration_s, 5))
    assert np.all(np.isfinite(a[..., :3])) and np.all(np.isfinite(pos)) and np.all(np.isfinite(rot))
    assert not np.any(np.isinf(a))  # NaN in the dip / ip column means "from the synergy" (Motion docstring)


# ------------------------------------------------------------------ table sets (tables.yaml + tables.npz)

@pytest.fixture(scope="module")
def table_base(tmp_path_factory, hand):
    d = save_tables(make_set(hand), tmp_path_factory.mktemp("tables") / "base")
    meta = yaml.safe_load((d / "tables.yaml").read_text())
    npz = arrays_path(d)
    meta.pop("arrays_file")  # the fuzzed copies keep their arrays in the legacy tables.npz
    (d / "tables.npz").write_bytes(npz.read_bytes())
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    return d, meta, arrays


def _write_set(d, meta_text: str, npz: bytes):
    d.mkdir(parents=True, exist_ok=True)
    (d / "tables.yaml").write_text(meta_text)
    (d / "tables.npz").write_bytes(npz)


def _load_ok_or_table_error(d) -> None:
    try:
        ts = load_tables(d)
    except TableError as e:
        assert str(d) in str(e)
        return
    for s in ts.stacks.values():
        assert np.all(np.isfinite(s.values))
        v, c = s.lookup1(float(s.area[0, 0]), float(s.perimeter[0, 0]), *[float(g[0]) for g in s.key_grid])
        assert math.isfinite(v) and math.isfinite(c)


@SLOW
@given(st.dictionaries(st.sampled_from(["format", "format_version", "name", "hand_profile", "hand", "normalisation",
                                        "units", "kinds", "arrays_sha256", "generated", "geometry_hash", "x"]),
                       json_values, max_size=4))
def test_table_metadata_mutations(table_base, tmp_path_factory, changes):
    EXECUTIONS["tables.yaml mutations"] += 1
    src, meta, _ = table_base
    m = {**meta, **changes, "arrays_sha256": None}
    d = tmp_path_factory.mktemp("tm")
    _write_set(d, yaml.safe_dump(m), (src / "tables.npz").read_bytes())
    _load_ok_or_table_error(d)


def _mutated(a: np.ndarray, how: str | None):
    return {"nan": lambda: np.where(a == a.flat[0], np.nan, a), "inf": lambda: np.where(a != 0, a * np.inf, np.inf),
            "shape": lambda: a.reshape(-1), "dtype": lambda: a.astype(np.float16),
            "empty": lambda: np.zeros((0,) + a.shape[1:]), "scalar": lambda: np.float64(1.0),
            "negative": lambda: -a, "bool": lambda: a > 0, "str": lambda: a.astype(str),
            "reverse": lambda: a[::-1].copy(), None: lambda: a}[how]()


@SLOW
@given(st.dictionaries(st.sampled_from(["total_flexion__values", "thumb_total__keys", "thumb_total__area",
                                        "total_flexion__counts", "thumb_total__perimeter", "extra"]),
                       st.sampled_from(["nan", "inf", "shape", "dtype", "empty", "huge_claim", "scalar", "negative",
                                        "bool", "str", "reverse"]), min_size=1, max_size=3))
def test_table_array_mutations(table_base, tmp_path_factory, muts):
    EXECUTIONS["tables.npz mutations"] += 1
    src, meta, arrays = table_base
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        names = set(arrays) | set(muts)
        for k in sorted(names):
            a = arrays.get(k, np.zeros(3))
            how = muts.get(k)
            b = io.BytesIO()
            if how == "huge_claim":
                np.lib.format.write_array_header_1_0(b, {"descr": "<f8", "fortran_order": False,
                                                         "shape": (2**40, 2**10)})
            else:
                a = _mutated(a, how)
                np.save(b, np.asarray(a))
            zf.writestr(f"{k}.npy", b.getvalue())
    d = tmp_path_factory.mktemp("ta")
    _write_set(d, yaml.safe_dump({**meta, "arrays_sha256": None}), buf.getvalue())
    _load_ok_or_table_error(d)


@SLOW
@given(st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=8), st.booleans())
def test_table_npz_byte_flips(table_base, tmp_path_factory, flips, truncate):
    EXECUTIONS["tables.npz byte flips"] += 1
    src, meta, _ = table_base
    b = bytearray((src / "tables.npz").read_bytes())
    for i, v in flips:
        b[i % len(b)] = v
    if truncate:
        b = b[: flips[0][0] % len(b)]
    d = tmp_path_factory.mktemp("tb")
    _write_set(d, yaml.safe_dump({**meta, "arrays_sha256": None}), bytes(b))
    _load_ok_or_table_error(d)


# ------------------------------------------------------------------ the control channel of a running daemon

@pytest.fixture(scope="module")
def running_daemon(tmp_path_factory, hand, camera):
    import os

    rt = tmp_path_factory.mktemp("rt")
    old = os.environ.get("GLOVEDRV_RUNTIME_DIR")
    os.environ["GLOVEDRV_RUNTIME_DIR"] = str(rt)
    path = socket_path("fuzz")
    ctx = ComponentContext(hand, camera, {})

    def reloader(profile, camera_name):
        from glovedrv.daemon import Components
        from glovedrv.profile.io import load_camera_profile, load_hand_profile

        h = load_hand_profile(profile or "default_right")
        c = load_camera_profile(camera_name or "webcam_640x480")
        return Components(ComponentContext(h, c, {}), PipelineDouble(), None)

    d = Daemon(SourceDouble(n=None, fps=100), PipelineDouble(), [], ctx=ctx, reloader=reloader,
               config=DaemonConfig(control_path=path, stats_interval_s=0))
    def serve() -> None:
        with d:
            d.run()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    end = time.monotonic() + 60  # the control socket appears once the daemon runs; a failure bound only
    while not path.exists() and time.monotonic() < end:
        time.sleep(0.01)
    yield d, path
    d.stop("fuzz end")
    t.join(30)
    if old is None:
        os.environ.pop("GLOVEDRV_RUNTIME_DIR", None)
    else:
        os.environ["GLOVEDRV_RUNTIME_DIR"] = old


def _ask(path, payload: bytes) -> list[dict]:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(12)
    with s:
        s.connect(str(path))
        s.sendall(payload)
        s.shutdown(socket.SHUT_WR)
        buf = b""
        while True:
            chunk = s.recv(65536)
            if not chunk:
                break
            buf += chunk
    return [json.loads(x) for x in buf.split(b"\n") if x.strip()]


def _check_answers(d, answers, n_lines):
    assert len(answers) == n_lines, answers
    for a in answers:
        assert isinstance(a, dict) and isinstance(a.get("ok"), bool)
        if not a["ok"]:
            assert isinstance(a.get("error"), str) and a["error"]
    assert d.status()["running"]


@FAST
@given(st.binary(max_size=300).filter(lambda b: b"\n" not in b and b.strip()))
def test_control_channel_random_bytes(running_daemon, data):
    EXECUTIONS["control random bytes"] += 1
    d, path = running_daemon
    _check_answers(d, _ask(path, data + b"\n"), 1)


@FAST
@given(json_values | st.dictionaries(st.just("cmd"), st.sampled_from(["status", "reload", "switch", "dance", ""])
                                     | json_values, min_size=1).flatmap(
    lambda base: st.dictionaries(st.sampled_from(["profile", "camera", "x"]), json_values | st.sampled_from(
        ["default_left", "../../etc/passwd", "/etc/passwd", "nope", "webcam_640x480", "a" * 300])).map(
        lambda extra: {**base, **extra})))
def test_control_channel_json_lines(running_daemon, req):
    EXECUTIONS["control json"] += 1
    d, path = running_daemon
    if isinstance(req, dict) and req.get("cmd") == "stop":
        return
    line = json.dumps(req).encode()
    _check_answers(d, _ask(path, line + b"\n"), 1)


def test_control_channel_oversized_deep_and_many_lines(running_daemon):
    d, path = running_daemon
    EXECUTIONS["control fixed cases"] += 4
    assert _ask(path, b"x" * 70_000) == [{"ok": False, "error": "request line too long"}]
    deep = _ask(path, b"[" * 60_000 + b"\n")
    _check_answers(d, deep, 1)
    many = _ask(path, b'{"cmd": "status"}\n' * 20 + b"garbage\n")
    _check_answers(d, many, 21)
    assert _ask(path, b"\xff\xfe\n")[0]["ok"] is False
    assert request({"cmd": "status"}, path=path)["ok"]


def test_struct_layouts_are_what_the_fuzzers_assume():
    assert len(GOOD_PACKET) == PACKET_SIZE and decode(GOOD_PACKET).counter == 7
    assert len(pack_report(_estimate())) == REPORT_SIZE
    assert struct.calcsize("<4sBBBBIIQQ") == 32


@FAST
@given(st.sampled_from(["profile", "camera"]), st.sampled_from(
    ["/dev/zero", "/dev/urandom", "/proc/self/mem", "/", "fifo", "a" * 60_000, "NaN", "x.yaml", "\x00"])
    | st.floats(allow_nan=True, allow_infinity=True) | st.integers(-10**30, 10**30))
def test_control_switch_to_unreadable_files_and_non_finite_values(running_daemon, tmp_path_factory, key, value):
    """Answered with one short error, never read without bound (a FIFO, /dev/zero), the daemon stays up."""
    from glovedrv.errors import MAX_MESSAGE_CHARS

    EXECUTIONS["control hostile switch"] += 1
    d, path = running_daemon
    if value == "fifo":
        fifo = tmp_path_factory.mktemp("f") / "p.yaml"
        os.mkfifo(fifo)
        value = str(fifo)
    answers = _ask(path, json.dumps({"cmd": "switch", key: value}).encode() + b"\n")
    _check_answers(d, answers, 1)
    assert answers[0]["ok"] is False and len(answers[0]["error"]) <= MAX_MESSAGE_CHARS + 60, answers
