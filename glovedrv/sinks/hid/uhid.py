"""Linux ``/dev/uhid`` backend: a real kernel HID device that any app reads through hidraw/hidapi.

Event layout from the kernel's ``include/uapi/linux/uhid.h`` (every struct is
``__packed__``, little-endian on the machines glovedrv runs on):

- ``struct uhid_event { __u32 type; union { ... } u; }``, 4376 bytes: the
  largest member is ``uhid_create2_req`` (4372 bytes).
- ``uhid_create2_req``: ``name[128] phys[64] uniq[64] __u16 rd_size __u16 bus
  __u32 vendor __u32 product __u32 version __u32 country
  rd_data[HID_MAX_DESCRIPTOR_SIZE = 4096]``.
- ``uhid_input2_req``: ``__u16 size; __u8 data[UHID_DATA_MAX = 4096]``. The
  kernel zero-extends short writes, so an INPUT2 event is written as
  ``6 + len(report)`` bytes.
- kernel -> user: START (``__u64 dev_flags``), STOP, OPEN, CLOSE, OUTPUT,
  GET_REPORT (``__u32 id, __u8 rnum, __u8 rtype``), SET_REPORT (``id, rnum,
  rtype, __u16 size, data``). GET_REPORT / SET_REPORT must be answered
  (``*_REPLY``) or the caller (e.g. ``HIDIOCGINPUT``) waits for a timeout.

The device is created with ``UHID_CREATE2`` on :meth:`UhidDevice.open` and
removed with ``UHID_DESTROY`` on :meth:`UhidDevice.close`.
"""

from __future__ import annotations

import errno
import logging
import os
import struct
import time
from types import TracebackType

from glovedrv.errors import SinkError
from glovedrv.sinks.hid.descriptor import GLOVE_DESCRIPTOR, REPORT_ID, DeviceIdentity

log = logging.getLogger(__name__)

UHID_PATH = "/dev/uhid"

# enum uhid_event_type
UHID_DESTROY = 1
UHID_START = 2
UHID_STOP = 3
UHID_OPEN = 4
UHID_CLOSE = 5
UHID_OUTPUT = 6
UHID_GET_REPORT = 9
UHID_GET_REPORT_REPLY = 10
UHID_CREATE2 = 11
UHID_INPUT2 = 12
UHID_SET_REPORT = 13
UHID_SET_REPORT_REPLY = 14

# enum uhid_report_type
UHID_FEATURE_REPORT, UHID_OUTPUT_REPORT, UHID_INPUT_REPORT = 0, 1, 2

HID_MAX_DESCRIPTOR_SIZE = 4096
UHID_DATA_MAX = 4096

# linux/input.h bus types. hidapi's hidraw backend lists only USB / Bluetooth (and, in
# newer releases, I2C / SPI) devices, so the default is BUS_USB.
BUS_TYPES = {"usb": 0x03, "bluetooth": 0x05, "virtual": 0x06}

CREATE2 = struct.Struct(f"<I128s64s64sHHIIII{HID_MAX_DESCRIPTOR_SIZE}s")
INPUT2_HEADER = struct.Struct("<IH")
GET_REPORT = struct.Struct("<IIBB")  # type, id, rnum, rtype
GET_REPORT_REPLY_HEADER = struct.Struct("<IIHH")  # type, id, err, size (+ data)
SET_REPORT_HEADER = struct.Struct("<IIBBH")  # type, id, rnum, rtype, size (+ data)
SET_REPORT_REPLY = struct.Struct("<IIH")  # type, id, err
START = struct.Struct("<IQ")
STARTUP_GRACE_S = 2.0  # EINVAL on INPUT2 this soon after CREATE2 means "not running yet": drop, don't fail
EVENT_SIZE = CREATE2.size  # sizeof(struct uhid_event) = 4 + sizeof(uhid_create2_req)


def _cstr(text: str, size: int) -> bytes:
    """NUL-terminated, truncated to fit ``size`` bytes (struct.pack pads with zeros)."""
    return text.encode("utf-8")[: size - 1]


def create2_event(descriptor: bytes, ident: DeviceIdentity, *, bus: int = BUS_TYPES["usb"],
                  phys: str = "", uniq: str = "") -> bytes:
    """A full ``UHID_CREATE2`` event (:data:`EVENT_SIZE` bytes)."""
    if not 0 < len(descriptor) <= HID_MAX_DESCRIPTOR_SIZE:
        raise ValueError(f"report descriptor is {len(descriptor)} bytes (1..{HID_MAX_DESCRIPTOR_SIZE})")
    return CREATE2.pack(UHID_CREATE2, _cstr(ident.name, 128), _cstr(phys, 64), _cstr(uniq, 64),
                        len(descriptor), bus, ident.vendor, ident.product, ident.version, ident.country,
                        descriptor)


def input2_event(report: bytes) -> bytes:
    """A ``UHID_INPUT2`` event carrying one input report (short write: header + data)."""
    if len(report) > UHID_DATA_MAX:
        raise ValueError(f"report of {len(report)} bytes exceeds UHID_DATA_MAX ({UHID_DATA_MAX})")
    return INPUT2_HEADER.pack(UHID_INPUT2, len(report)) + bytes(report)


def destroy_event() -> bytes:
    return struct.pack("<I", UHID_DESTROY)


def get_report_reply_event(req_id: int, err: int, data: bytes = b"") -> bytes:
    return GET_REPORT_REPLY_HEADER.pack(UHID_GET_REPORT_REPLY, req_id, err, len(data)) + bytes(data)


def set_report_reply_event(req_id: int, err: int) -> bytes:
    return SET_REPORT_REPLY.pack(UHID_SET_REPORT_REPLY, req_id, err)


def _open_error(path: str, e: OSError) -> SinkError:
    if e.errno == errno.ENOENT:
        return SinkError(f"{path} not found: load the uhid kernel module (sudo modprobe uhid) and give your "
                         "user access to it (docs/hid.md), or use hid:file:PATH")
    if e.errno in (errno.EACCES, errno.EPERM):
        return SinkError(f"{path}: permission denied: add the udev rule from docs/hid.md "
                         "(KERNEL==\"uhid\", MODE=\"0660\", GROUP=\"input\") or run as a member of its group")
    return SinkError(f"{path}: cannot open ({e.strerror}); see docs/hid.md")


class UhidDevice:
    """One virtual HID device on ``/dev/uhid``; a context manager.

    ``fd`` lets tests (or a privileged launcher) hand in an already-open
    descriptor; it is then used as-is and closed on :meth:`close`.
    """

    def __init__(self, descriptor: bytes = GLOVE_DESCRIPTOR, ident: DeviceIdentity | None = None, *,
                 path: str = UHID_PATH, bus: str = "usb", phys: str = "", uniq: str = "",
                 fd: int | None = None) -> None:
        if bus not in BUS_TYPES:
            raise SinkError(f"hid:uhid: bus={bus!r} is not one of {', '.join(BUS_TYPES)}")
        self.descriptor = bytes(descriptor)
        self.ident = ident or DeviceIdentity()
        self.path = path
        self.bus = BUS_TYPES[bus]
        self.phys = phys
        self.uniq = uniq
        self._fd = fd
        self._given_fd = fd is not None
        self._created = False
        self._created_at = 0.0
        self.started = False  # kernel sent UHID_START (device is live)
        self.opened = False  # some reader has the hidraw node open (UHID_OPEN)
        self.last_report = b""
        self.dropped = 0

    # ------------------------------------------------------------ lifecycle
    def open(self) -> None:
        if self._created:
            return
        if self._fd is None:
            try:
                self._fd = os.open(self.path, os.O_RDWR | os.O_NONBLOCK | os.O_CLOEXEC)
            except OSError as e:
                raise _open_error(self.path, e) from None
        try:
            os.write(self._fd, create2_event(self.descriptor, self.ident, bus=self.bus, phys=self.phys,
                                             uniq=self.uniq))
        except OSError as e:
            self._close_fd()
            raise SinkError(f"{self.path}: UHID_CREATE2 rejected ({e.strerror}): the kernel refused the "
                            "device; see docs/hid.md") from None
        self._created = True
        self._created_at = time.monotonic()
        log.info("uhid: created %r (%04x:%04x)", self.ident.name, self.ident.vendor, self.ident.product)
        self.poll()

    def close(self) -> None:
        if self._fd is None:
            return
        if self._created:
            try:
                os.write(self._fd, destroy_event())
            except OSError as e:
                log.warning("uhid: UHID_DESTROY failed (%s); the kernel removes the device on close", e.strerror)
        self._created = False
        self.started = self.opened = False
        self._close_fd()

    def _close_fd(self) -> None:
        if self._fd is not None:
            try:
                os.close(self._fd)
            finally:
                self._fd = None

    def __enter__(self) -> UhidDevice:
        self.open()
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    # ------------------------------------------------------------ I/O
    def write(self, report: bytes) -> bool:
        """Send one input report; False when it was dropped (device not started yet / queue full)."""
        if self._fd is None or not self._created:
            raise SinkError(f"{self.path}: device is not open")
        self.poll()
        self.last_report = bytes(report)
        try:
            os.write(self._fd, input2_event(report))
        except OSError as e:
            starting = time.monotonic() - self._created_at < STARTUP_GRACE_S
            if e.errno == errno.EAGAIN or (e.errno == errno.EINVAL and starting):
                # the kernel rejects input (EINVAL) until the device is running
                self.dropped += 1
                return False
            raise SinkError(f"{self.path}: UHID_INPUT2 failed ({e.strerror}); the virtual device is gone, "
                            "it will be re-created") from None
        return True

    def poll(self) -> int:
        """Read and answer every pending kernel event (non-blocking); returns how many."""
        n = 0
        while self._fd is not None:
            try:
                buf = os.read(self._fd, EVENT_SIZE)
            except BlockingIOError:
                break
            except OSError as e:
                if e.errno == errno.EAGAIN:
                    break
                raise SinkError(f"{self.path}: reading kernel events failed ({e.strerror})") from None
            if len(buf) < 4:
                break
            n += 1
            self._handle(buf)
        return n

    def _handle(self, buf: bytes) -> None:
        (etype,) = struct.unpack_from("<I", buf)
        if etype == UHID_START:
            self.started = True
            log.debug("uhid: START")
        elif etype == UHID_STOP:
            self.started = False
        elif etype == UHID_OPEN:
            self.opened = True
            log.debug("uhid: a reader opened the device")
        elif etype == UHID_CLOSE:
            self.opened = False
        elif etype == UHID_GET_REPORT and len(buf) >= GET_REPORT.size:
            _, req, rnum, rtype = GET_REPORT.unpack_from(buf)
            if rtype == UHID_INPUT_REPORT and rnum == REPORT_ID and self.last_report:
                self._reply(get_report_reply_event(req, 0, self.last_report))
            else:
                self._reply(get_report_reply_event(req, errno.EIO))
        elif etype == UHID_SET_REPORT and len(buf) >= SET_REPORT_HEADER.size:
            _, req, _, _, _ = SET_REPORT_HEADER.unpack_from(buf)
            self._reply(set_report_reply_event(req, errno.EIO))  # the glove has no output/feature reports
        # UHID_OUTPUT and unknown events are ignored

    def _reply(self, event: bytes) -> None:
        assert self._fd is not None
        try:
            os.write(self._fd, event)
        except OSError as e:
            log.warning("uhid: reply to the kernel failed (%s)", e.strerror)
