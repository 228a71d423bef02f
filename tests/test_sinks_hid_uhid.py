"""/dev/uhid events against the kernel's struct layout, and the device's event handling.

The kernel side is played by the other end of a SOCK_SEQPACKET socket pair
(message boundaries are kept, like reads and writes on /dev/uhid). The layout
is checked against a ctypes transcription of include/uapi/linux/uhid.h.
"""

from __future__ import annotations

import ctypes
import errno
import glob
import os
import socket
import struct
import time

import numpy as np
import pytest

from glovedrv.errors import SinkError
from glovedrv.joints import FINGERS
from glovedrv.sinks.hid import uhid
from glovedrv.sinks.hid.descriptor import GLOVE_DESCRIPTOR, REPORT_SIZE, DeviceIdentity
from glovedrv.sinks.hid.report import decode_report, pack_report
from glovedrv.sinks.hid.sink import HidSink, make_hid_sink
from glovedrv.types import Estimate, FingerState


# ---- include/uapi/linux/uhid.h, transcribed (all structs are __attribute__((__packed__)))
class Create2Req(ctypes.LittleEndianStructure):
    _pack_ = 1
    _fields_ = [("name", ctypes.c_uint8 * 128), ("phys", ctypes.c_uint8 * 64), ("uniq", ctypes.c_uint8 * 64),
                ("rd_size", ctypes.c_uint16), ("bus", ctypes.c_uint16), ("vendor", ctypes.c_uint32),
                ("product", ctypes.c_uint32), ("version", ctypes.c_uint32), ("country", ctypes.c_uint32),
                ("rd_data", ctypes.c_uint8 * 4096)]


class Input2Req(ctypes.LittleEndianStructure):
    _pack_ = 1
    _fields_ = [("size", ctypes.c_uint16), ("data", ctypes.c_uint8 * 4096)]


class OutputReq(ctypes.LittleEndianStructure):
    _pack_ = 1
    _fields_ = [("data", ctypes.c_uint8 * 4096), ("size", ctypes.c_uint16), ("rtype", ctypes.c_uint8)]


class GetReportReplyReq(ctypes.LittleEndianStructure):
    _pack_ = 1
    _fields_ = [("id", ctypes.c_uint32), ("err", ctypes.c_uint16), ("size", ctypes.c_uint16),
                ("data", ctypes.c_uint8 * 4096)]


class SetReportReq(ctypes.LittleEndianStructure):
    _pack_ = 1
    _fields_ = [("id", ctypes.c_uint32), ("rnum", ctypes.c_uint8), ("rtype", ctypes.c_uint8),
                ("size", ctypes.c_uint16), ("data", ctypes.c_uint8 * 4096)]


class EventUnion(ctypes.Union):
    _pack_ = 1
    _fields_ = [("create2", Create2Req), ("input2", Input2Req), ("output", OutputReq),
                ("get_report_reply", GetReportReplyReq), ("set_report", SetReportReq),
                ("start", ctypes.c_uint64)]


class UhidEvent(ctypes.LittleEndianStructure):
    _pack_ = 1
    _fields_ = [("type", ctypes.c_uint32), ("u", EventUnion)]


def estimate(v: float = 12.34) -> Estimate:
    a = np.full((5, 4), v)
    return Estimate(seq=0, timestamp_ns=0, hand="right", angles_deg=a, wrist=None,
                    fingers={f: FingerState(True, "ik", 0.9) for f in FINGERS})


def test_struct_sizes_and_offsets_match_the_kernel_header():
    assert ctypes.sizeof(Create2Req) == 4372
    assert ctypes.sizeof(UhidEvent) == uhid.EVENT_SIZE == 4376
    assert Create2Req.rd_size.offset == 256 and Create2Req.bus.offset == 258
    assert Create2Req.vendor.offset == 260 and Create2Req.country.offset == 272 and Create2Req.rd_data.offset == 276
    assert UhidEvent.u.offset == 4
    # enum uhid_event_type
    assert (uhid.UHID_DESTROY, uhid.UHID_START, uhid.UHID_OPEN, uhid.UHID_GET_REPORT) == (1, 2, 4, 9)
    assert (uhid.UHID_GET_REPORT_REPLY, uhid.UHID_CREATE2, uhid.UHID_INPUT2, uhid.UHID_SET_REPORT) == (10, 11, 12, 13)


def test_create2_event_fields():
    ident = DeviceIdentity(name="x" * 300, vendor=0x1209, product=0xBEEF, version=0x0102, country=0)
    raw = uhid.create2_event(GLOVE_DESCRIPTOR, ident, bus=uhid.BUS_TYPES["usb"], phys="glovedrv", uniq="u1")
    assert len(raw) == ctypes.sizeof(UhidEvent)
    ev = UhidEvent.from_buffer_copy(raw)
    c = ev.u.create2
    assert ev.type == uhid.UHID_CREATE2 == 11
    assert bytes(c.name).rstrip(b"\0") == b"x" * 127 and c.name[127] == 0  # NUL-terminated, truncated
    assert bytes(c.phys).rstrip(b"\0") == b"glovedrv" and bytes(c.uniq).rstrip(b"\0") == b"u1"
    assert (c.rd_size, c.bus, c.vendor, c.product, c.version) == (len(GLOVE_DESCRIPTOR), 0x03, 0x1209, 0xBEEF, 0x0102)
    assert bytes(c.rd_data)[: c.rd_size] == GLOVE_DESCRIPTOR and not any(bytes(c.rd_data)[c.rd_size:])
    with pytest.raises(ValueError):
        uhid.create2_event(b"\0" * 4097, ident)


def test_input2_event_fields():
    rep = pack_report(estimate())
    raw = uhid.input2_event(rep)
    assert len(raw) == 4 + 2 + REPORT_SIZE  # short write; the kernel zero-extends
    ev = UhidEvent.from_buffer_copy(raw + bytes(ctypes.sizeof(UhidEvent) - len(raw)))
    assert ev.type == uhid.UHID_INPUT2 == 12
    assert ev.u.input2.size == REPORT_SIZE and bytes(ev.u.input2.data)[:REPORT_SIZE] == rep


@pytest.fixture
def fake_kernel():
    dev_end, kernel = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    dev_end.setblocking(False)
    kernel.settimeout(2.0)
    fd = dev_end.detach()
    yield fd, kernel
    kernel.close()


def kernel_event(etype: int, payload: bytes = b"") -> bytes:
    return struct.pack("<I", etype) + payload


def test_device_lifecycle_against_a_fake_kernel(fake_kernel):
    fd, kernel = fake_kernel
    sink = HidSink("hid:uhid", backend=uhid.UhidDevice(fd=fd))
    with sink:
        ev = UhidEvent.from_buffer_copy(kernel.recv(8192))
        assert ev.type == uhid.UHID_CREATE2 and ev.u.create2.rd_size == len(GLOVE_DESCRIPTOR)
        kernel.send(kernel_event(uhid.UHID_START, struct.pack("<Q", 0)))
        kernel.send(kernel_event(uhid.UHID_OPEN))
        sink.send(estimate(45.5))
        dev = sink.backend
        assert dev.started and dev.opened
        raw = kernel.recv(8192)
        (etype, size) = struct.unpack_from("<IH", raw)
        assert etype == uhid.UHID_INPUT2 and size == REPORT_SIZE
        assert decode_report(raw[6:6 + size]).angles_deg[3, 2] == pytest.approx(45.5)
        # GET_REPORT of the input report is answered with the last report; others with EIO
        kernel.send(kernel_event(uhid.UHID_GET_REPORT, struct.pack("<IBB", 77, 1, uhid.UHID_INPUT_REPORT)))
        kernel.send(kernel_event(uhid.UHID_GET_REPORT, struct.pack("<IBB", 78, 3, uhid.UHID_FEATURE_REPORT)))
        kernel.send(kernel_event(uhid.UHID_SET_REPORT, struct.pack("<IBBH", 79, 1, 0, 1) + b"\x01"))
        time.sleep(0.01)
        assert dev.poll() == 3
        r1 = UhidEvent.from_buffer_copy(kernel.recv(8192).ljust(ctypes.sizeof(UhidEvent), b"\0"))
        assert r1.type == uhid.UHID_GET_REPORT_REPLY
        g = r1.u.get_report_reply
        assert (g.id, g.err, g.size) == (77, 0, REPORT_SIZE)
        assert bytes(g.data)[:REPORT_SIZE] == dev.last_report
        r2 = UhidEvent.from_buffer_copy(kernel.recv(8192).ljust(ctypes.sizeof(UhidEvent), b"\0"))
        assert (r2.type, r2.u.get_report_reply.id, r2.u.get_report_reply.err) == (10, 78, errno.EIO)
        r3 = kernel.recv(8192)
        assert struct.unpack("<IIH", r3) == (uhid.UHID_SET_REPORT_REPLY, 79, errno.EIO)
    assert struct.unpack("<I", kernel.recv(8192)) == (uhid.UHID_DESTROY,)


def test_input_before_start_is_dropped_then_fails(fake_kernel, monkeypatch):
    fd, kernel = fake_kernel
    dev = uhid.UhidDevice(fd=fd)
    dev.open()
    real_write = os.write

    def einval_on_input(f, data):
        if f == fd and struct.unpack_from("<I", data)[0] == uhid.UHID_INPUT2:
            raise OSError(errno.EINVAL, "Invalid argument")
        return real_write(f, data)

    monkeypatch.setattr(uhid.os, "write", einval_on_input)
    assert dev.write(pack_report(estimate())) is False and dev.dropped == 1
    dev._created_at -= 10 * uhid.STARTUP_GRACE_S  # long after creation, EINVAL means the device is gone
    with pytest.raises(SinkError, match="UHID_INPUT2"):
        dev.write(pack_report(estimate()))
    monkeypatch.setattr(uhid.os, "write", real_write)
    dev.close()


def test_missing_dev_uhid_is_one_clear_error(tmp_path):
    sink = make_hid_sink(f"hid:uhid?path={tmp_path / 'uhid'}", None)
    with pytest.raises(SinkError) as e:
        sink.open()
    msg = str(e.value)
    assert "not found" in msg and "modprobe uhid" in msg and "hid:file:" in msg and "\n" not in msg


@pytest.mark.parametrize("url", ["hid:uhid:extra", "hid:uhid?bus=pci", "hid:uhid?vid=xyz", "hid:uhid?colour=red"])
def test_bad_uhid_urls(url):
    with pytest.raises(SinkError, match="hid:uhid"):
        make_hid_sink(url, None)


def _hidraw_for(name: str) -> str | None:
    for uevent in glob.glob("/sys/class/hidraw/hidraw*/device/uevent"):
        with open(uevent) as f:
            if f"HID_NAME={name}" in f.read():
                return "/dev/" + uevent.split("/")[4]
    return None


@pytest.mark.hardware
@pytest.mark.skipif(not os.access("/dev/uhid", os.W_OK), reason="needs a writable /dev/uhid (modprobe uhid)")
def test_real_uhid_device_delivers_reports_through_hidraw():
    name = f"glovedrv test {os.getpid()}"
    sink = make_hid_sink(f"hid:uhid?name={name}", None)
    with sink:
        node = None
        for _ in range(100):
            sink.backend.poll()
            node = _hidraw_for(name)
            if node:
                break
            time.sleep(0.02)
        assert node, "the kernel created no hidraw node"
        fd = os.open(node, os.O_RDONLY | os.O_NONBLOCK)
        try:
            for _ in range(100):
                sink.send(estimate(33.0))
                try:
                    data = os.read(fd, 256)
                    break
                except BlockingIOError:
                    time.sleep(0.02)
            assert decode_report(data).angles_deg[0, 0] == pytest.approx(33.0)
        finally:
            os.close(fd)
