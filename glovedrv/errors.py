"""One exception type per domain; every message names the file, key or device.

All derive from :class:`GlovedrvError`, which the CLI turns into a one-line
message on stderr and exit status 2 (bad usage or bad input).
"""

from __future__ import annotations


def short_repr(value: object, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters, for error messages that quote bad input."""
    r = repr(value)
    return r if len(r) <= limit else r[: limit - 3] + "..."


class GlovedrvError(Exception):
    """Base of every error glovedrv reports to a user (exit status 2)."""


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
