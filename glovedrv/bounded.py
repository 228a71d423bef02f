"""Bounded reads: at most a limit, from regular files only.

Every input file glovedrv parses (profiles, poses, motions, images, ground truth) is read
through :func:`read_bounded`, so ``/dev/zero``, a FIFO or a 20 GB file given as a profile or an
image is refused at once with one line, instead of hanging (a FIFO with no writer) or
allocating until the kernel kills the process.
"""

from __future__ import annotations

import errno
import os
import stat
from collections.abc import Callable

Fail = Callable[[str], Exception]  # message -> the caller's domain error (which names the file)

_CHUNK = 1 << 20


def read_bounded(path: str | os.PathLike[str], limit_bytes: int, fail: Fail) -> bytes:
    """The whole content of the regular file ``path``, refused (``raise fail(message)``) when it is over
    ``limit_bytes``, missing, unreadable, or not a regular file (a FIFO, device, socket or folder).

    The file is opened without blocking (a FIFO with no writer would block the open), checked with
    ``fstat`` on that descriptor (no race with a rename), and read at most ``limit_bytes + 1`` bytes.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise fail("file not found") from None
    except OSError as e:
        raise fail(f"cannot read ({e.strerror or e})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise fail(f"is {_kind(st.st_mode)}, not a regular file (give the path of a file)")
        if st.st_size > limit_bytes:
            raise fail(f"file is {st.st_size:,} bytes, over the {limit_bytes:,}-byte limit")
        parts: list[bytes] = []
        got = 0
        while got <= limit_bytes:  # st_size can lie (a file growing meanwhile, /proc): count what arrives
            try:
                chunk = os.read(fd, min(_CHUNK, limit_bytes + 1 - got))
            except OSError as e:
                if e.errno == errno.EINTR:
                    continue
                raise fail(f"cannot read ({e.strerror or e})") from None
            if not chunk:
                break
            parts.append(chunk)
            got += len(chunk)
        if got > limit_bytes:
            raise fail(f"file is over the {limit_bytes:,}-byte limit")
        return b"".join(parts)
    finally:
        os.close(fd)


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"
