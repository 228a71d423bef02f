"""The per-user profile store (names, locations). Issue 7 extends this module."""

from __future__ import annotations

import re

from glovedrv.errors import ProfileError

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def check_name(name: str) -> str:
    """Accept only plain profile names: no path separators, no leading dot, <= 64 chars."""
    if not _NAME.match(name) or ".." in name:
        raise ProfileError(
            "invalid profile name (use letters, digits, '_', '-', '.'; no paths; at most 64 chars)",
            path=name,
        )
    return name
