"""One exception type per domain; every message names the file, key or device.

All derive from :class:`GlovedrvError`, which the CLI turns into a one-line
message on stderr and exit status 2 (bad usage or bad input).
"""

from __future__ import annotations

MAX_MESSAGE_CHARS = 300  # an error message longer than this keeps its head and tail


def clip(text: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """``text`` cut in the middle to at most ``limit`` characters, for messages that quote bad input.

    The head (which names the file, key or URL) and the tail (which says what is wrong) are kept:
    ``--sink 'udp://AAAA...[99,880 characters cut]...AAA': unknown option 'x'``.
    """
    if len(text) <= limit:
        return text
    keep = max(limit - len(f"...[{len(text):,} characters cut]..."), 2)  # the marker fits in the limit
    head, tail = text[: (keep + 1) // 2], text[len(text) - keep // 2:]
    return f"...[{len(text) - len(head) - len(tail):,} characters cut]...".join((head, tail))


def short_repr(value: object, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters, for error messages that quote bad input."""
    r = repr(value)
    return r if len(r) <= limit else r[: limit - 3] + "..."


class GlovedrvError(Exception):
    """Base of every error glovedrv reports to a user (exit status 2).

    Its message is :func:`clip`-ped: a 100 KB input quoted in it does not become a 100 KB line.
    """

    def __str__(self) -> str:
        return clip(super().__str__())


class ProfileError(GlovedrvError):
    """A hand or camera profile (or a pose/motion file) is missing, unreadable or invalid.

    The message has the form ``FILE: KEY: what is wrong (what to do)``.
    """

    def __init__(self, message: str, *, path: str | None = None, key: str | None = None) -> None:
        self.path = path
        self.key = key
        parts = [p for p in (path, key) if p]
        super().__init__(": ".join([*parts, message]))


class CaptureError(GlovedrvError):
    """A capture source (camera, video, image folder) cannot deliver frames."""


class TableError(GlovedrvError):
    """A table set on disk is missing, corrupt or does not fit the profile."""


class SinkError(GlovedrvError):
    """An output sink (UDP, OSC, HID, OpenGloves) cannot be opened or written."""


class PluginError(GlovedrvError):
    """A plugin failed to load or registered something invalid."""


class UsageError(GlovedrvError):
    """A command line is malformed (unknown source/sink scheme, bad value)."""
