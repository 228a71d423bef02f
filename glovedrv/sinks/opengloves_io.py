"""Where OpenGloves lines go: a pty the sink creates, the driver's Windows named pipe, tty settings.

Used by :mod:`glovedrv.sinks.opengloves` (files, FIFOs and existing serial ports use
:class:`glovedrv.sinks.hid.file_backend.NonBlockingWriter`).
"""

from __future__ import annotations

import logging
import os
import struct
import sys
import time
from typing import Any

from glovedrv.errors import SinkError

log = logging.getLogger(__name__)

STALE_LINES = 2  # a created pty keeps at most this many unread lines


def configure_tty(fd: int, baud: int, label: str) -> None:
    """Raw mode (no CR/LF translation, no echo) and the baud rate, for serial ports and ptys (POSIX only;
    on Windows the port keeps the settings made in Device Manager / mode.com)."""
    if sys.platform == "win32" or not os.isatty(fd):
        return
    import termios
    import tty

    speed = getattr(termios, f"B{baud}", None)
    if speed is None:
        raise SinkError(f"{label}: baud={baud} is not a standard rate (e.g. 115200)")
    tty.setraw(fd)
    attrs = termios.tcgetattr(fd)
    attrs[4] = attrs[5] = speed
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


class PtyWriter:
    """``opengloves:pty:LINK``: a new pseudo-terminal whose slave is symlinked at LINK for a consumer to open.

    When more than :data:`STALE_LINES` unread lines queue up (nobody reads), the
    queue is flushed, so a consumer that opens the pty later sees fresh lines.
    What the consumer writes back (the driver's force feedback / haptics lines)
    is read on every write and discarded, keeping the last complete line.
    """

    def __init__(self, link: str, *, label: str) -> None:
        self.link, self.label = link, label
        self.master: int | None = None
        self.slave: int | None = None
        self.dropped = 0
        self.feedback_lines = 0  # complete lines the consumer wrote back
        self.last_feedback = ""
        self._partial = b""

    def open(self) -> None:
        if os.path.lexists(self.link) and not os.path.islink(self.link):
            raise SinkError(f"{self.label}: {self.link} exists and is not a symlink (pick another path)")
        self.master, self.slave = os.openpty()
        configure_tty(self.slave, 115200, self.label)
        os.set_blocking(self.master, False)
        name = os.ttyname(self.slave)
        try:
            if os.path.islink(self.link):
                os.unlink(self.link)
            os.symlink(name, self.link)
        except OSError as e:
            self.close()
            raise SinkError(f"{self.label}: cannot create the symlink {self.link} ({e.strerror})") from None
        log.info("%s: OpenGloves lines on %s (-> %s)", self.label, self.link, name)

    def drain(self) -> None:
        """Read (and drop) whatever the consumer wrote back, so its writes never block or fail."""
        assert self.master is not None
        while True:
            try:
                chunk = os.read(self.master, 65536)
            except (BlockingIOError, OSError):  # nothing there (EAGAIN), or no consumer has the slave open (EIO)
                return
            if not chunk:
                return
            *lines, self._partial = (self._partial + chunk).split(b"\n")
            if lines:
                self.feedback_lines += len(lines)
                self.last_feedback = lines[-1].decode("ascii", "replace").strip()
            self._partial = self._partial[-256:]

    def write(self, data: bytes) -> bool:
        assert self.master is not None and self.slave is not None
        import fcntl
        import termios

        self.drain()
        pending = struct.unpack("i", fcntl.ioctl(self.slave, termios.FIONREAD, b"\0\0\0\0"))[0]
        if pending > STALE_LINES * len(data):
            termios.tcflush(self.slave, termios.TCIFLUSH)  # nobody reads: keep only fresh lines
        for attempt in range(2):
            try:
                os.write(self.master, data)
                return True
            except BlockingIOError:
                # the count above lags the line discipline (it runs asynchronously), so the buffer can
                # fill with unread lines anyway: drop those, not the fresh one, and write it again
                if attempt == 0:
                    termios.tcflush(self.slave, termios.TCIOFLUSH)
        self.dropped += 1
        return False

    def close(self) -> None:
        if os.path.islink(self.link):
            try:
                os.unlink(self.link)
            except OSError:
                pass
        for fd in (self.master, self.slave):
            if fd is not None:
                os.close(fd)
        self.master = self.slave = None


class WindowsPipeWriter:
    """Client end of the driver's named pipe; reconnects (every second) while the driver is not running."""

    def __init__(self, path: str, *, label: str) -> None:
        self.path, self.label = path, label
        self._f: Any = None
        self._next_try = 0.0
        self.dropped = 0

    def open(self) -> None:
        if sys.platform != "win32":
            raise SinkError(f"{self.label}: the OpenGloves named pipe exists only on Windows; on Linux use "
                            "opengloves:/dev/ttyXXX, opengloves:pty:LINK or ?format=pipe_v2 with a file")
        self._connect()

    def _connect(self) -> None:
        self._next_try = time.monotonic() + 1.0
        try:
            self._f = open(self.path, "wb", buffering=0)  # noqa: SIM115 - kept open across frames
        except OSError as e:
            log.debug("%s: %s not available yet (%s)", self.label, self.path, e)
            self._f = None

    def write(self, data: bytes) -> bool:
        if self._f is None and time.monotonic() >= self._next_try:
            self._connect()
        if self._f is None:
            self.dropped += 1
            return False
        try:
            self._f.write(data)
            return True
        except OSError as e:
            log.info("%s: pipe closed (%s); reconnecting", self.label, e)
            self.close()
            self.dropped += 1
            return False

    def close(self) -> None:
        f, self._f = self._f, None
        if f is not None:
            try:
                f.close()
            except OSError:
                pass
