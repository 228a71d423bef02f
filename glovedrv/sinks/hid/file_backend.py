"""File / FIFO / character-device backend, and the non-blocking writer the OpenGloves sink shares.

``hid:file:PATH`` writes each 64-byte report to PATH:

- a regular file (created or truncated; ``?append=1`` appends) -- a recording;
- a FIFO (``mkfifo``): opened without blocking; while no reader has it open,
  reports are dropped and the open is retried, and when the reader goes away
  (EPIPE) the writer waits for the next one;
- a character device such as a Linux USB gadget's ``/dev/hidg0`` (a Raspberry
  Pi Zero then *is* a USB glove with this descriptor) or a serial port.

``?prefix=u16`` puts each report's length before it (2 bytes, little-endian);
the default ``none`` writes bare 64-byte reports (self-framing, and what
``/dev/hidg0`` needs). Writes never block: when the reader is slow, reports are
dropped and counted, never queued.
"""

from __future__ import annotations

import errno
import logging
import os
import re
import stat
import struct
import sys
import time
from types import TracebackType

from glovedrv.errors import SinkError

log = logging.getLogger(__name__)

PREFIXES = ("none", "u16")
REOPEN_INTERVAL_S = 0.5  # how often a FIFO without a reader is re-tried
_WIN_DEVICE = re.compile(r"^(\\\\\.\\.+|COM\d+)$", re.IGNORECASE)  # \\.\COM7, COM7 (Windows devices)
_NONBLOCK = getattr(os, "O_NONBLOCK", 0)


class NonBlockingWriter:
    """Writes whole messages to a file, FIFO or character device without ever blocking.

    ``write`` returns False when the message was dropped (no reader yet, reader
    too slow, reader gone). A message only partly accepted by a tty is finished
    before the next one, so line or record framing is never torn.
    """

    def __init__(self, path: str, *, label: str, append: bool = False) -> None:
        self.path = path
        self.label = label
        self.append = append
        self.fd: int | None = None
        self.kind = ""  # "file" | "fifo" | "chardev"
        self.dropped = 0
        self.written = 0
        self._pending = b""
        self._next_try = 0.0
        self._waiting_logged = False

    @property
    def connected(self) -> bool:
        return self.fd is not None

    def open(self) -> None:
        if sys.platform == "win32" and _WIN_DEVICE.match(self.path):
            self.kind = "chardev"  # serial port: no create / truncate; COM10+ need the \\.\ prefix
            dev = self.path if self.path.startswith("\\\\.\\") else "\\\\.\\" + self.path
            self._open_fd(os.O_WRONLY | getattr(os, "O_BINARY", 0), dev)
            return
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            st = None
        except OSError as e:
            raise SinkError(f"{self.label}: cannot stat {self.path} ({e.strerror})") from None
        if st is not None and stat.S_ISDIR(st.st_mode):
            raise SinkError(f"{self.label}: {self.path} is a directory (give a file, FIFO or device path)")
        if st is not None and stat.S_ISFIFO(st.st_mode):
            self.kind = "fifo"
            self._try_open_fifo()
            return
        if st is not None and stat.S_ISCHR(st.st_mode):
            self.kind = "chardev"
            flags = os.O_WRONLY | _NONBLOCK | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
        else:
            self.kind = "file"
            flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if self.append else os.O_TRUNC)
            flags |= getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
        self._open_fd(flags)

    def _open_fd(self, flags: int, path: str | None = None) -> None:
        try:
            self.fd = os.open(path or self.path, flags, 0o644)
        except FileNotFoundError:
            raise SinkError(f"{self.label}: {self.path}: no such file or directory (create the folder first)") \
                from None
        except PermissionError:
            raise SinkError(f"{self.label}: {self.path}: permission denied (check its owner/group, "
                            "e.g. add yourself to the dialout or input group)") from None
        except OSError as e:
            raise SinkError(f"{self.label}: cannot open {self.path} ({e.strerror})") from None

    def _try_open_fifo(self) -> None:
        self._next_try = time.monotonic() + REOPEN_INTERVAL_S
        try:
            self.fd = os.open(self.path, os.O_WRONLY | _NONBLOCK | getattr(os, "O_CLOEXEC", 0))
        except OSError as e:
            if e.errno != errno.ENXIO:  # ENXIO: no reader has the FIFO open yet
                raise SinkError(f"{self.label}: cannot open FIFO {self.path} ({e.strerror})") from None
            if not self._waiting_logged:
                log.info("%s: waiting for a reader on FIFO %s (dropping until then)", self.label, self.path)
                self._waiting_logged = True
            return
        self._waiting_logged = False
        log.info("%s: a reader opened FIFO %s", self.label, self.path)

    def write(self, data: bytes) -> bool:
        if self.fd is None:
            if self.kind == "fifo" and time.monotonic() >= self._next_try:
                self._try_open_fifo()
            if self.fd is None:
                self.dropped += 1
                return False
        if self._pending and not self._flush_pending():
            self.dropped += 1
            return False
        try:
            n = os.write(self.fd, data)
        except BlockingIOError:
            self.dropped += 1
            return False
        except BrokenPipeError:
            self._lost_reader()
            self.dropped += 1
            return False
        except OSError as e:
            if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                self.dropped += 1
                return False
            raise SinkError(f"{self.label}: writing {self.path} failed ({e.strerror})") from None
        if n < len(data):
            self._pending = data[n:]
            self._flush_pending()
        self.written += 1
        return True

    def _flush_pending(self) -> bool:
        assert self.fd is not None
        try:
            n = os.write(self.fd, self._pending)
        except (BlockingIOError, InterruptedError):
            return False
        except BrokenPipeError:
            self._lost_reader()
            return False
        self._pending = self._pending[n:]
        return not self._pending

    def _lost_reader(self) -> None:
        log.info("%s: the reader of %s went away; waiting for the next one", self.label, self.path)
        self._close_fd()
        self._pending = b""

    def _close_fd(self) -> None:
        if self.fd is not None:
            try:
                os.close(self.fd)
            except OSError:
                pass
            self.fd = None

    def close(self) -> None:
        self._close_fd()
        self._pending = b""

    def __enter__(self) -> NonBlockingWriter:
        self.open()
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


class FileDevice:
    """``hid:file:PATH`` -- reports to a file, FIFO or character device (see the module docstring)."""

    def __init__(self, path: str, *, prefix: str = "none", append: bool = False,
                 rdesc_path: str | None = None, descriptor: bytes = b"") -> None:
        if prefix not in PREFIXES:
            raise SinkError(f"hid:file:{path}: prefix={prefix!r} is not one of {', '.join(PREFIXES)}")
        self.prefix = prefix
        self.rdesc_path = rdesc_path
        self.descriptor = descriptor
        self.writer = NonBlockingWriter(path, label=f"hid:file:{path}", append=append)

    @property
    def dropped(self) -> int:
        return self.writer.dropped

    def open(self) -> None:
        if self.rdesc_path:
            try:
                with open(self.rdesc_path, "wb") as f:
                    f.write(self.descriptor)
            except OSError as e:
                raise SinkError(f"hid:file: cannot write the descriptor to {self.rdesc_path} ({e.strerror})") \
                    from None
        self.writer.open()

    def write(self, report: bytes) -> bool:
        data = struct.pack("<H", len(report)) + report if self.prefix == "u16" else report
        return self.writer.write(data)

    def close(self) -> None:
        self.writer.close()
