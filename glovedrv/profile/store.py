"""The per-user profile store: hand and camera profiles, table sets and the current selection.

Layout (root = :func:`glovedrv.profile.io.user_store_dir`: ``$GLOVEDRV_HOME``, else
``$XDG_CONFIG_HOME/glovedrv``, else ``~/.config/glovedrv``)::

    <root>/hands/<name>.yaml     hand profiles
    <root>/cameras/<name>.yaml   camera profiles
    <root>/tables/<name>/        table sets (written by ``glovedrv tables build``)
    <root>/current.yaml          the current selection: {hand: NAME, camera: NAME}

Built-in profiles live flat in ``glovedrv/data/profiles`` (:func:`glovedrv.profile.io.builtin_profiles_dir`);
their kind is read from each file's ``kind`` key. A user profile with a built-in's
name shadows it (``resolve`` looks in the store first), so creating one needs ``force``.
Every write is atomic (:func:`glovedrv.profile.io.atomic_write_text`); names pass
:func:`check_name`, so nothing is ever written outside the store.
"""

from __future__ import annotations

import logging
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict

from glovedrv.errors import ProfileError
from glovedrv.profile import io as pio
from glovedrv.profile.io import PROFILE_NAME as _NAME
from glovedrv.profile.io import check_name
from glovedrv.profile.models import CameraProfile, HandProfile

log = logging.getLogger(__name__)


Kind = Literal["hand", "camera"]
KINDS: tuple[Kind, ...] = ("hand", "camera")
KIND_DIRS: dict[str, str] = {"hand": "hands", "camera": "cameras"}
#: what is current when current.yaml does not say
DEFAULT_SELECTION: dict[str, str] = {"hand": "default_right", "camera": "webcam_640x480"}
CURRENT_FILE = "current.yaml"
STALE_TEMP_S = 600.0  # temp files of writes killed mid-save are swept after this age

Profile = HandProfile | CameraProfile


def check_kind(kind: str) -> Kind:
    if kind not in KINDS:
        raise ProfileError(f"unknown profile kind {kind!r} (use 'hand' or 'camera')", key="kind")
    return kind  # type: ignore[return-value]


@dataclass(frozen=True)
class StoredProfile:
    """One profile the store can see."""

    name: str
    kind: Kind
    origin: Literal["user", "builtin"]
    path: Path
    current: bool = False
    shadowed: bool = False  # a built-in hidden by a user profile of the same name


class Selection(BaseModel):
    """The current hand and camera profile names (``current.yaml``)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    hand: str = DEFAULT_SELECTION["hand"]
    camera: str = DEFAULT_SELECTION["camera"]


def detect_kind(data: Any, default: Kind = "hand") -> Kind:
    """A parsed document's ``kind`` key when it is a known kind, else ``default``."""
    if isinstance(data, dict) and data.get("kind") in KINDS:
        return data["kind"]  # type: ignore[no-any-return]
    return default


def load_profile_file(path: str | os.PathLike[str], kind: Kind | None = None) -> Profile:
    """Load and validate (with migration) a profile file of either kind.

    With ``kind`` None the file's own ``kind`` key decides (hand when absent); with a
    kind given, a file of the other kind is an error naming the file.
    """
    p = Path(path)
    data = pio.read_yaml(p)
    found = detect_kind(data, kind or "hand")
    if kind is not None and isinstance(data, dict) and "kind" in data and data["kind"] != kind:
        raise ProfileError(f"is a {data['kind']!r} profile, not a {kind!r} one (check --kind / --camera)",
                           path=str(p), key="kind")
    return pio.load_hand_profile(p) if found == "hand" else pio.load_camera_profile(p)


def mirrored(prof: HandProfile, hand: str) -> HandProfile:
    """The same hand for the other side: x of every hand-frame point negated, outline order kept CCW."""
    if hand == prof.hand:
        return prof
    data = prof.model_dump(mode="python")
    for g in data["fingers"].values():
        g["base_mm"][0] = 0.0 - g["base_mm"][0]  # 0.0 - x: no "-0.0" in the file
    data["palm"]["outline_mm"] = [[0.0 - x, y] for x, y in reversed(data["palm"]["outline_mm"])]
    data["markers"]["aruco"]["center_mm"][0] = 0.0 - data["markers"]["aruco"]["center_mm"][0]
    data["hand"] = hand
    return HandProfile.model_validate(data)


class ProfileStore:
    """The user's profile directory. Cheap to build; nothing is created until a write."""

    def __init__(self, root: str | os.PathLike[str] | None = None,
                 builtin_dir: str | os.PathLike[str] | None = None) -> None:
        self.root = Path(root) if root is not None else pio.user_store_dir()
        self.builtin_dir = Path(builtin_dir) if builtin_dir is not None else pio.builtin_profiles_dir()

    # -- locations -------------------------------------------------------------------------
    def kind_dir(self, kind: Kind) -> Path:
        return self.root / KIND_DIRS[check_kind(kind)]

    @property
    def tables_dir(self) -> Path:
        return self.root / "tables"

    @property
    def current_file(self) -> Path:
        return self.root / CURRENT_FILE

    def user_path(self, name: str, kind: Kind) -> Path:
        return self.kind_dir(kind) / f"{check_name(name)}.yaml"

    def table_dir(self, name: str) -> Path:
        """Where the table set of hand profile ``name`` lives in the store."""
        return self.tables_dir / check_name(name)

    def builtin_path(self, name: str, kind: Kind) -> Path | None:
        p = self.builtin_dir / f"{check_name(name)}.yaml"
        if p.is_file() and self._builtin_kind(p) == kind:
            return p
        return None

    @staticmethod
    def _builtin_kind(p: Path) -> Kind | None:
        try:
            data = pio.read_yaml(p)
        except ProfileError:
            return None
        return data.get("kind") if isinstance(data, dict) and data.get("kind") in KINDS else None

    # -- queries -------------------------------------------------------------------------
    def entries(self, kind: Kind) -> list[StoredProfile]:
        """User profiles then built-ins of ``kind``, each sorted by name; the current one marked."""
        cur = getattr(self.current(), check_kind(kind))
        user: list[StoredProfile] = []
        d = self.kind_dir(kind)
        if d.is_dir():
            for p in sorted(d.glob("*.yaml")):
                if _NAME.match(p.stem) and ".." not in p.stem:
                    user.append(StoredProfile(p.stem, kind, "user", p, current=p.stem == cur))
        names = {e.name for e in user}
        builtin: list[StoredProfile] = []
        if self.builtin_dir.is_dir():
            for p in sorted(self.builtin_dir.glob("*.yaml")):
                if _NAME.match(p.stem) and self._builtin_kind(p) == kind:
                    shadowed = p.stem in names
                    builtin.append(StoredProfile(p.stem, kind, "builtin", p,
                                                 current=p.stem == cur and not shadowed, shadowed=shadowed))
        return user + builtin

    def table_sets(self) -> list[str]:
        d = self.tables_dir
        return sorted(p.name for p in d.iterdir() if p.is_dir() and _NAME.match(p.name)) if d.is_dir() else []

    def find(self, name: str, kind: Kind | None = None) -> StoredProfile:
        """The profile ``name`` (user store first, then built-ins); ``kind`` None tries hand, then camera."""
        check_name(name)
        for k in (check_kind(kind),) if kind else KINDS:
            up = self.user_path(name, k)
            if up.is_file():
                return StoredProfile(name, k, "user", pio.confined(up, self.root))
            bp = self.builtin_path(name, k)
            if bp is not None:
                return StoredProfile(name, k, "builtin", bp)
        what = f"{kind} profile" if kind else "hand or camera profile"
        raise ProfileError(f"no {what} with this name (`glovedrv profile list` shows what exists)", path=name)

    def load(self, name_or_path: str | os.PathLike[str], kind: Kind | None = None) -> Profile:
        """Load a profile by store name or by file path (validated, migrated)."""
        s = str(name_or_path)
        if looks_like_path(s):
            return load_profile_file(s, kind)
        entry = self.find(s, kind)
        return load_profile_file(entry.path, entry.kind)

    def current(self) -> Selection:
        """The current selection; defaults for whatever current.yaml does not name."""
        p = self.current_file
        if not p.exists():
            return Selection()
        try:
            data = pio.read_yaml(p)
            if data is None:
                return Selection()
            sel = pio.validate(Selection, data, path=str(p))
        except ProfileError as e:
            raise ProfileError(f"{e} (`glovedrv profile use NAME` replaces this file)") from None
        for k in KINDS:
            try:
                check_name(getattr(sel, k))
            except ProfileError:
                raise ProfileError(f"invalid profile name {getattr(sel, k)!r} (run `glovedrv profile use NAME`)",
                                   path=str(p), key=k) from None
        return sel

    # -- writes ----------------------------------------------------------------------------
    def save(self, prof: Profile, *, force: bool = False) -> Path:
        """Write ``prof`` as ``<kind dir>/<prof.name>.yaml``, atomically.

        Refuses to replace an existing user profile, or to shadow a built-in, unless ``force``.
        """
        kind: Kind = prof.kind
        dest = self.user_path(prof.name, kind)
        if not force:
            if dest.exists():
                raise ProfileError(f"a {kind} profile with this name already exists in the store "
                                   "(use --force to replace it, or another --name)", path=str(dest))
            if self.builtin_path(prof.name, kind) is not None:
                raise ProfileError(f"would hide the built-in {kind} profile of the same name "
                                   "(use --force, or another --name)", path=prof.name)
        self._check_writable(dest)
        self._sweep_stale_temps(dest.parent)
        pio.save_profile(prof, dest)
        log.info("saved %s profile %r to %s", kind, prof.name, dest)
        return dest

    def import_file(self, src: str | os.PathLike[str], *, kind: Kind | None = None, name: str | None = None,
                    force: bool = False) -> Path:
        """Validate ``src`` (migrating older versions), then save it into the store under ``name``."""
        prof = load_profile_file(src, kind)
        if isinstance(prof, HandProfile) and prof.tables is not None:
            prof = prof.model_copy(update={"tables": _rebased_tables(prof.tables, Path(src))})
        if name is not None:
            prof = prof.model_copy(update={"name": check_name(name)})
        else:
            try:
                check_name(prof.name)
            except ProfileError:
                raise ProfileError(f"its name {prof.name!r} is not a valid store name (give --name NAME)",
                                   path=str(src), key="name") from None
        return self.save(prof, force=force)

    def export(self, name_or_path: str, dest: str | os.PathLike[str], *, kind: Kind | None = None,
               force: bool = False) -> Path:
        """Write a validated copy (at the current schema version) of a profile to ``dest``."""
        prof = self.load(name_or_path, kind)
        d = Path(dest)
        if d.is_dir():
            raise ProfileError("is a directory (give a file name, e.g. NAME.yaml)", path=str(d))
        if d.exists() and not force:
            raise ProfileError("already exists (use --force to overwrite it)", path=str(d))
        self._check_writable(d)
        pio.save_profile(prof, d)
        return d

    def delete(self, name: str, kind: Kind | None = None, *, force: bool = False) -> Path:
        """Delete a user profile. Built-ins cannot be deleted; the current one needs ``force``."""
        check_name(name)
        kinds = (check_kind(kind),) if kind else KINDS
        found = [k for k in kinds if self.user_path(name, k).is_file()]
        if not found:
            if any(self.builtin_path(name, k) is not None for k in kinds):
                raise ProfileError("is a built-in profile; built-ins cannot be deleted", path=name)
            raise ProfileError("no such profile in the store (`glovedrv profile list` shows what exists)", path=name)
        if len(found) > 1:
            raise ProfileError("both a hand and a camera profile have this name (give --kind hand|camera)",
                               path=name)
        k = found[0]
        sel = self.current()
        is_current = getattr(sel, k) == name
        if is_current and not force:
            raise ProfileError(f"is the current {k} profile (select another with `glovedrv profile use`, "
                               "or use --force)", path=name)
        p = self.user_path(name, k)
        p.unlink()
        if is_current:
            self._write_current(sel.model_copy(update={k: DEFAULT_SELECTION[k]}))
            log.warning("deleted the current %s profile %r; current is now %r", k, name, DEFAULT_SELECTION[k])
        return p

    def use(self, hand: str | None = None, camera: str | None = None) -> Selection:
        """Select the current hand and/or camera profile (each must exist and validate)."""
        if hand is None and camera is None:
            raise ProfileError("nothing to select (give a hand profile NAME and/or --camera NAME)")
        try:
            sel = self.current()
        except ProfileError as e:  # a broken current.yaml is replaced, not a reason to refuse
            log.warning("replacing unreadable selection (%s)", e)
            sel = Selection()
        update: dict[str, str] = {}
        for k, n in (("hand", hand), ("camera", camera)):
            if n is not None:
                self.load(n, k)  # type: ignore[arg-type]
                update[k] = n
        sel = sel.model_copy(update=update)
        self._write_current(sel)
        return sel

    def remove_table_set(self, name: str) -> bool:
        d = self.table_dir(name)
        if d.is_dir() and not d.is_symlink():
            shutil.rmtree(d)
            return True
        return False

    # -- helpers ---------------------------------------------------------------------------
    def _write_current(self, sel: Selection) -> None:
        self._check_writable(self.current_file)
        pio.atomic_write_text(self.current_file, pio.dump_yaml(sel.model_dump()))

    @staticmethod
    def _check_writable(dest: Path) -> None:
        if dest.is_symlink():
            raise ProfileError("is a symbolic link; refusing to replace it (remove it first)", path=str(dest))
        if dest.exists() and hasattr(os, "getuid") and dest.stat().st_uid != os.getuid() and os.getuid() != 0:
            raise ProfileError("belongs to another user; refusing to replace it", path=str(dest))

    @staticmethod
    def _sweep_stale_temps(d: Path) -> None:
        """Remove temp files left by writers killed mid-save (older than STALE_TEMP_S)."""
        if not d.is_dir():
            return
        now = time.time()
        for t in d.glob(".*.tmp"):
            try:
                if now - t.stat().st_mtime > STALE_TEMP_S:
                    t.unlink()
            except OSError:
                pass


def _rebased_tables(tables: str, src: Path) -> str | None:
    """A ``tables`` path relative to the imported file, made absolute; None (with a warning) if it is gone."""
    t = Path(tables)
    full = t if t.is_absolute() else (src.parent / t).resolve()
    if full.is_dir():
        return str(full)
    log.warning("%s: its table set %s does not exist; imported without tables (run `glovedrv tables build`)",
                src, full)
    return None


def looks_like_path(s: str) -> bool:
    """The rule of :func:`glovedrv.profile.io.resolve`: a .yaml/.yml name, a path with a separator, or a file."""
    p = Path(s)
    return p.suffix in (".yaml", ".yml") or os.sep in s or (os.altsep is not None and os.altsep in s) or p.is_file()
