"""Profile schema versions and the upgrade path between them.

Every profile file carries ``schema_version`` (an int). :data:`MIGRATIONS` maps
a version ``v`` to the function that turns a ``v`` document into a ``v + 1``
one; :func:`upgrade` chains them up to :data:`~glovedrv.profile.models.SCHEMA_VERSION`
*in memory*, before validation, and logs a warning naming the file (the file on
disk is untouched: ``glovedrv profile import FILE --force`` or re-saving writes the
upgraded form). A file newer than this glovedrv knows is refused with a clear
:class:`~glovedrv.errors.ProfileError`. A file without ``schema_version`` is read
as the current version (the schema's default).

Adding version N+1: bump ``SCHEMA_VERSION`` in models.py, then register an
upgrade from N here with ``@migration(N)``; it receives a plain dict (already a
copy) and the profile kind (``"hand"`` or ``"camera"``), and returns the dict in
the N+1 layout *including* ``schema_version: N+1`` (raise :class:`MigrationProblem`
for a document it cannot upgrade).

Version 0 is the pre-release draft layout (hand profiles had ``limits`` instead
of ``limits_deg``; camera profiles had ``width`` and ``height`` instead of
``resolution``). It is kept so old drafts still load and so the path is exercised.
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Callable
from typing import Any

from glovedrv.errors import ProfileError
from glovedrv.profile.models import SCHEMA_VERSION

log = logging.getLogger(__name__)

Upgrade = Callable[[dict[str, Any], str], dict[str, Any]]

#: from_version -> function upgrading a document of that version to from_version + 1
MIGRATIONS: dict[int, Upgrade] = {}

OLDEST_SUPPORTED = 0


class MigrationProblem(Exception):
    """Raised by an upgrade function for a document it cannot upgrade; becomes a ProfileError."""

    def __init__(self, message: str, *, key: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.key = key


def migration(from_version: int) -> Callable[[Upgrade], Upgrade]:
    """Decorator registering the upgrade ``from_version -> from_version + 1``."""

    def deco(fn: Upgrade) -> Upgrade:
        if from_version in MIGRATIONS:
            raise ValueError(f"a migration from schema_version {from_version} is already registered")
        MIGRATIONS[from_version] = fn
        return fn

    return deco


@migration(0)
def _v0_to_v1(data: dict[str, Any], kind: str) -> dict[str, Any]:
    if kind == "hand" and "limits" in data:
        if "limits_deg" in data:
            raise MigrationProblem("has both 'limits' (schema 0) and 'limits_deg' (schema 1); keep one",
                                   key="limits")
        data["limits_deg"] = data.pop("limits")
    if kind == "camera" and ("width" in data or "height" in data):
        if "resolution" in data:
            raise MigrationProblem("has both 'width'/'height' (schema 0) and 'resolution' (schema 1); keep one",
                                   key="resolution")
        data["resolution"] = [data.pop("width", None), data.pop("height", None)]
    data["schema_version"] = 1
    return data


def version_of(data: dict[str, Any], *, path: str) -> int:
    """The document's ``schema_version`` (the current one when absent)."""
    v = data.get("schema_version", SCHEMA_VERSION)
    if isinstance(v, bool) or not isinstance(v, int):
        raise ProfileError(f"must be an integer (got {v!r})", path=path, key="schema_version")
    return v


def upgrade(data: Any, *, kind: str, path: str) -> tuple[Any, int]:
    """Bring a parsed profile document to the current schema version, in memory.

    Returns ``(document, original_version)``. Anything that is not a mapping is
    returned unchanged (validation reports it). Raises ProfileError for a version
    newer than this glovedrv knows, older than the oldest upgradeable one, or a
    gap in the migration registry.
    """
    if data is None:
        raise ProfileError(f"file is empty (expected a {kind} profile; see docs/profiles.md)", path=path)
    if not isinstance(data, dict):
        return data, SCHEMA_VERSION
    original = version_of(data, path=path)
    if original > SCHEMA_VERSION:
        raise ProfileError(
            f"version {original} was written by a newer glovedrv (this one reads up to "
            f"{SCHEMA_VERSION}); upgrade glovedrv to use this profile",
            path=path, key="schema_version",
        )
    if original < OLDEST_SUPPORTED:
        raise ProfileError(
            f"version {original} is older than the oldest supported ({OLDEST_SUPPORTED})",
            path=path, key="schema_version",
        )
    if original == SCHEMA_VERSION:
        return data, original
    doc = copy.deepcopy(data)
    v = original
    while v < SCHEMA_VERSION:
        step = MIGRATIONS.get(v)
        if step is None:
            raise ProfileError(f"no upgrade from schema_version {v} is known (this is a glovedrv bug)",
                               path=path, key="schema_version")
        try:
            doc = step(doc, kind)
        except MigrationProblem as e:
            raise ProfileError(e.message, path=path, key=e.key) from None
        nv = version_of(doc, path=path)
        if nv != v + 1:
            raise ProfileError(f"upgrade from schema_version {v} produced {nv} (this is a glovedrv bug)",
                               path=path, key="schema_version")
        v = nv
    log.warning("%s: schema_version %d upgraded in memory to %d (the file is unchanged; "
                "`glovedrv profile import FILE --force` saves the upgraded form)", path, original, v)
    return doc, original
