"""hid:file (file / FIFO), hid:hidapi (real library and a stand-in), URL parsing and registration."""

from __future__ import annotations

import os
import struct
import sys
import types

import numpy as np
import pluggy
import pytest

from glovedrv import hookspecs
from glovedrv.errors import SinkError
from glovedrv.joints import FINGERS
from glovedrv.sinks import opengloves
from glovedrv.sinks.hid import file_backend
from glovedrv.sinks.hid import sink as hid_sink
from glovedrv.sinks.hid.descriptor import GLOVE_DESCRIPTOR, REPORT_SIZE
from glovedrv.sinks.hid.hidapi_backend import HidapiDevice
from glovedrv.sinks.hid.report import decode_report
from glovedrv.sinks.hid.sink import HidSink, make_hid_sink
from glovedrv.types import Estimate, FingerState


def estimate(k: int) -> Estimate:
    a = np.arange(20, dtype=float).reshape(5, 4) + k
    return Estimate(seq=k, timestamp_ns=k, hand="left", angles_deg=a, wrist=None,
                    fingers={f: FingerState(False, "table", 0.4) for f in FINGERS})


def test_file_backend_raw_and_length_prefixed(tmp_path):
    raw, pre, rd = tmp_path / "raw.bin", tmp_path / "pre.bin", tmp_path / "glove.rdesc"
    s1, s2 = make_hid_sink(f"hid:file:{raw}?rdesc={rd}", None), make_hid_sink(f"hid:file:{pre}?prefix=u16", None)
    with s1, s2:
        for k in range(5):
            s1.send(estimate(k))
            s2.send(estimate(k))
    assert rd.read_bytes() == GLOVE_DESCRIPTOR
    data = raw.read_bytes()
    assert len(data) == 5 * REPORT_SIZE
    for k in range(5):
        dec = decode_report(data[k * REPORT_SIZE:(k + 1) * REPORT_SIZE])
        assert dec.hand == "left" and dec.angles_deg[4, 3] == 19 + k and dec.source == ("table",) * 5
    p = pre.read_bytes()
    assert len(p) == 5 * (2 + REPORT_SIZE)
    for k in range(5):
        off = k * (2 + REPORT_SIZE)
        assert struct.unpack_from("<H", p, off) == (REPORT_SIZE,)
        assert decode_report(p[off + 2:off + 2 + REPORT_SIZE]).angles_deg[0, 0] == k


def test_file_backend_truncates_unless_append(tmp_path):
    path = tmp_path / "r.bin"
    for url in (f"hid:file:{path}", f"hid:file:{path}", f"hid:file:{path}?append=1"):
        with make_hid_sink(url, None) as s:
            s.send(estimate(0))
    assert path.stat().st_size == 2 * REPORT_SIZE


def test_fifo_never_blocks_and_follows_its_reader(tmp_path, monkeypatch):
    monkeypatch.setattr(file_backend, "REOPEN_INTERVAL_S", 0.0)
    fifo = tmp_path / "glove.fifo"
    os.mkfifo(fifo)
    sink = make_hid_sink(f"hid:file:{fifo}", None)
    sink.open()  # no reader yet: must not block nor fail
    sink.send(estimate(0))
    assert sink.dropped == 1 and sink.sent == 0
    rfd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
    sink.send(estimate(1))
    assert decode_report(os.read(rfd, 4096)).angles_deg[0, 0] == 1
    # a reader that stops reading: the pipe fills, reports are dropped, send never blocks
    for k in range(2000):
        sink.send(estimate(k))
    assert sink.dropped > 1
    os.close(rfd)  # reader gone -> EPIPE -> wait for the next reader, no exception
    sink.send(estimate(2))
    rfd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
    sink.send(estimate(3))
    assert decode_report(os.read(rfd, 4096)[:REPORT_SIZE]).angles_deg[0, 0] == 3
    os.close(rfd)
    sink.close()


def test_file_errors_are_sink_errors(tmp_path):
    with pytest.raises(SinkError, match="does not exist"):  # the folder: refused when the URL is read
        make_hid_sink(f"hid:file:{tmp_path}/missing/dir/x.bin", None)
    with pytest.raises(SinkError, match="is a directory"):
        make_hid_sink(f"hid:file:{tmp_path}", None).open()


@pytest.mark.parametrize("url, msg", [
    ("hid:bogus", "unknown HID backend"),
    ("hid:file:", "expected hid:file:PATH"),
    ("hid:file:/tmp/x?prefix=u32", "prefix"),
    ("hid:file:/tmp/x?append=maybe", "append"),
    ("hid:hidapi:1209", "VID:PID"),
    ("hid:hidapi:zz:0001", "not a hex number"),
    ("hid:hidapi:12345:0001", "outside"),
    ("hid:hidapi:1209:0001?x=1", "allowed: hand"),
    ("udp://x", "expected hid:"),
])
def test_bad_urls(url, msg):
    with pytest.raises(SinkError, match=msg):
        make_hid_sink(url, None)


def test_real_hidapi_without_a_device_is_one_clear_error():
    pytest.importorskip("hid")
    dev = HidapiDevice(0x1209, 0xFFFE)
    with pytest.raises(SinkError) as e:
        dev.open()
    assert "1209:fffe" in str(e.value) and "not found" in str(e.value)


class FakeHidDevice:
    fail_open = False
    write_result: int | None = None
    instances: list = []

    def __init__(self):
        self.opened_with = None
        self.writes: list[bytes] = []
        self.closed = False
        FakeHidDevice.instances.append(self)

    def open(self, vid, pid, serial=None):
        if FakeHidDevice.fail_open:
            raise OSError("open failed")
        self.opened_with = (vid, pid, serial)

    def set_nonblocking(self, v):
        return 0

    def write(self, data):
        self.writes.append(bytes(data))
        return len(data) if FakeHidDevice.write_result is None else FakeHidDevice.write_result

    def error(self):
        return "device disconnected"

    def close(self):
        self.closed = True


@pytest.fixture
def fake_hid(monkeypatch):
    mod = types.ModuleType("hid")
    mod.device = FakeHidDevice
    monkeypatch.setitem(sys.modules, "hid", mod)
    FakeHidDevice.fail_open, FakeHidDevice.write_result, FakeHidDevice.instances = False, None, []
    return FakeHidDevice


def test_hidapi_backend_writes_reports_with_the_report_id_first(fake_hid):
    with make_hid_sink("hid:hidapi:1209:00AB:SN42", None) as sink:
        sink.send(estimate(7))
    dev = fake_hid.instances[0]
    assert dev.opened_with == (0x1209, 0x00AB, "SN42") and dev.closed
    assert len(dev.writes) == 1 and dev.writes[0][0] == 1 and len(dev.writes[0]) == REPORT_SIZE
    assert decode_report(dev.writes[0]).angles_deg[2, 1] == 9 + 7


def test_hidapi_open_and_write_failures(fake_hid):
    fake_hid.fail_open = True
    with pytest.raises(SinkError, match="hid:hidapi:1209:0001: HID device not found"):
        make_hid_sink("hid:hidapi:1209:0001", None).open()
    fake_hid.fail_open = False
    fake_hid.write_result = -1
    sink = make_hid_sink("hid:hidapi:1209:0001", None)
    sink.open()
    with pytest.raises(SinkError, match="device disconnected"):
        sink.send(estimate(0))
    sink.close()  # the host closes and reopens a failed sink
    fake_hid.write_result = None
    sink.open()
    sink.send(estimate(0))
    assert sink.sent == 1


def test_builtin_plugin_registers_hid_and_opengloves():
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    pm.register(hid_sink)
    pm.register(opengloves)
    got = {}
    pm.hook.glovedrv_register_sinks(register=lambda name, factory: got.setdefault(name, factory))
    assert set(got) == {"hid", "opengloves"}
    assert isinstance(got["hid"]("hid:file:/dev/null", None), HidSink)


@pytest.mark.hardware
@pytest.mark.skipif(not os.environ.get("GLOVEDRV_HID_BRIDGE"),
                    reason="needs a HID bridge device: set GLOVEDRV_HID_BRIDGE=VID:PID")
def test_real_hid_bridge_accepts_reports():
    with make_hid_sink(f"hid:hidapi:{os.environ['GLOVEDRV_HID_BRIDGE']}", None) as sink:
        for k in range(10):
            sink.send(estimate(k))
    assert sink.sent == 10


def test_reader_module_decodes_recordings(tmp_path, capsys):
    import json

    from glovedrv.sinks.hid.__main__ import main

    raw, pre = tmp_path / "raw.bin", tmp_path / "pre.bin"
    for url in (f"hid:file:{raw}", f"hid:file:{pre}?prefix=u16"):
        with make_hid_sink(url, None) as s:
            for k in range(3):
                s.send(estimate(k))
    assert main([str(raw)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [json.loads(ln)["angles_deg"]["thumb"]["cm_palmar"] for ln in lines] == [0.0, 1.0, 2.0]
    assert main(["--prefix", "u16", str(pre)]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 3
    raw.write_bytes(raw.read_bytes()[:-5])
    assert main([str(raw)]) == 2 and "truncated" in capsys.readouterr().err
    assert main([str(tmp_path / "missing")]) == 2


def test_reader_module_prints_the_descriptor(capsysbinary):
    from glovedrv.sinks.hid.__main__ import main

    assert main(["--descriptor"]) == 0
    assert capsysbinary.readouterr().out == GLOVE_DESCRIPTOR
