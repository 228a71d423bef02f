"""Loading, validating and atomically writing profiles and other YAML inputs.

Every failure becomes one :class:`~glovedrv.errors.ProfileError` whose message
names the file and the key: ``x.yaml: fingers.index.lengths_mm.proximal:
must be > 0 (got -3.0)``. YAML is read with PyYAML's safe loader only (:func:`safe_load`).
"""

from __future__ import annotations

import logging
import os
import re
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from glovedrv.bounded import read_bounded
from glovedrv.errors import ProfileError, short_repr
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.resources import data_path

log = logging.getLogger(__name__)

M = TypeVar("M", bound=BaseModel)

# refuse absurd files before parsing them: a hand profile is about 4 KB, and pure-Python YAML parses only
# a few hundred KB per second on a busy machine
MAX_PROFILE_BYTES = 256 * 1024


# PyYAML's safe loader with libyaml's parser where PyYAML has it: the same safe constructor and results, parsed
# ~10x faster than in pure Python (a profile, the demo motion and a table set's metadata: ~0.1 s less at start-up)
SAFE_LOADER: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def safe_load(text: str) -> Any:
    """What ``yaml.safe_load(text)`` gives (the safe constructor: plain data only, tags refused), parsed by libyaml
    when PyYAML was built with it: the one way glovedrv reads YAML."""
    if SAFE_LOADER is yaml.SafeLoader:
        return yaml.safe_load(text)
    loader = SAFE_LOADER(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


PROFILE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")  # a plain profile name, no path


def check_name(name: str) -> str:
    """Accept only plain profile names: no path separators, no leading dot, <= 64 chars."""
    if not PROFILE_NAME.match(name) or ".." in name:
        raise ProfileError(
            "invalid profile name (use letters, digits, '_', '-', '.'; no paths; at most 64 chars)",
            path=name,
        )
    return name


def builtin_profiles_dir() -> Path:
    """Directory of the built-in profiles (``glovedrv/data/profiles`` in the package), or ``$GLOVEDRV_PROFILES_DIR``."""
    env = os.environ.get("GLOVEDRV_PROFILES_DIR")
    return Path(env) if env else data_path("profiles")


def user_store_dir() -> Path:
    """The user's profile store: ``$GLOVEDRV_HOME`` or ``$XDG_CONFIG_HOME/glovedrv``."""
    env = os.environ.get("GLOVEDRV_HOME")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(xdg) / "glovedrv"


def read_yaml(path: str | os.PathLike[str], limit_bytes: int = MAX_PROFILE_BYTES) -> Any:
    """Parse a YAML file safely; errors name the file (and line, for syntax errors).

    At most ``limit_bytes`` are read, from a regular file only (:func:`glovedrv.bounded.read_bounded`).
    """
    p = Path(path)
    raw = read_bounded(p, limit_bytes, lambda msg: ProfileError(msg, path=str(p)))
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ProfileError(f"cannot read as UTF-8 text ({e})", path=str(p)) from None
    try:
        return safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "YAML"
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ProfileError(f"{where}: invalid YAML ({problem})", path=str(p)) from None
    except RecursionError:  # "[[[[...": nesting deeper than the parser's stack
        raise ProfileError("YAML nested too deeply to be a glovedrv file", path=str(p)) from None


def _key_of(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _describe(err: dict[str, Any]) -> str:
    kind = err.get("type", "")
    msg = str(err.get("msg", "invalid"))
    if kind == "extra_forbidden":
        return "unknown key (check the spelling; see docs/profiles.md)"
    if kind == "missing":
        return "required key is missing"
    got = err.get("input")
    if isinstance(got, (int, float, str, bool)) or got is None:
        return f"{msg[0].lower()}{msg[1:]} (got {short_repr(got)})"
    return msg[0].lower() + msg[1:]


def validate(model: type[M], data: Any, *, path: str) -> M:
    """Validate ``data`` into ``model``; the first error becomes a ProfileError."""
    if not isinstance(data, dict):
        raise ProfileError(
            f"expected a mapping of keys at the top level, got {type(data).__name__}", path=path
        )
    try:
        return model.model_validate(data)
    except ValidationError as e:
        errs = e.errors()
        first = errs[0]
        loc = tuple(p for p in first.get("loc", ()) if not (isinstance(p, str) and p.startswith("function-")))
        more = f" (+{len(errs) - 1} more)" if len(errs) > 1 else ""
        raise ProfileError(_describe(dict(first)) + more, path=path, key=_key_of(loc)) from None


def resolve_file(name_or_path: str | os.PathLike[str], places: Sequence[tuple[Path, Path | None]], *,
                 check: Callable[[str], object], missing: str, unknown: Callable[[str], str],
                 exists: Callable[[Path], bool] = Path.exists) -> Path:
    """A name or a path -> an existing file; every failure is a ProfileError naming ``name_or_path``.

    A ``.yaml`` / ``.yml`` name, a name with a path separator or an existing file is a path (``missing``
    if ``exists`` says it is not there). Anything else is a name: ``check`` raises on a bad one, then
    ``<directory>/<name>.yaml`` is tried for each ``(directory, root)`` of ``places`` in order; a found file
    must lie under ``root`` (:func:`confined`; None: not checked). ``unknown(name)`` is the message when
    none exists. Each kind of file (profiles, motions) passes its own places and messages.
    """
    s = str(name_or_path)
    p = Path(s)
    if p.suffix in (".yaml", ".yml") or os.sep in s or p.exists():
        if not exists(p):
            raise ProfileError(missing, path=s)
        return p
    check(s)
    for d, root in places:
        c = d / f"{s}.yaml"
        if exists(c):
            return c if root is None else confined(c, root)
    raise ProfileError(unknown(s), path=s)


def resolve(name_or_path: str | os.PathLike[str], kind: str = "hands") -> Path:
    """A profile name (user store, then built-ins) or a path -> an existing file.

    ``kind`` is the store subdirectory: ``hands`` or ``cameras``.
    """
    store, builtin = user_store_dir(), builtin_profiles_dir()
    return resolve_file(name_or_path, [(store / kind, store), (builtin, builtin)], check=check_name,
                        missing="file not found",
                        unknown=lambda s: f"no profile named {s!r} (looked in {store / kind} and {builtin}; "
                                          "`glovedrv profile list` shows what exists)")


def confined(p: Path, root: Path) -> Path:
    """``p`` if it really lies under ``root``; a symbolic link leading out of it is a ProfileError."""
    try:
        inside = p.resolve().is_relative_to(root.resolve())
    except (OSError, RuntimeError):  # a symlink loop
        inside = False
    if not inside:
        raise ProfileError(f"is a symbolic link out of {root}; refusing to follow it (copy the file in, "
                           "or give its path)", path=str(p))
    return p


def load_hand_profile(name_or_path: str | os.PathLike[str]) -> HandProfile:
    p = resolve(name_or_path, "hands")
    prof = validate(HandProfile, _upgraded(read_yaml(p), "hand", str(p)), path=str(p))
    _check_hand_semantics(prof, str(p))
    return prof


def load_camera_profile(name_or_path: str | os.PathLike[str]) -> CameraProfile:
    p = resolve(name_or_path, "cameras")
    return validate(CameraProfile, _upgraded(read_yaml(p), "camera", str(p)), path=str(p))


def _upgraded(data: Any, kind: str, path: str) -> Any:
    """Older schema versions upgraded in memory; newer ones refused (profile/migrate.py)."""
    from glovedrv.profile.migrate import upgrade

    return upgrade(data, kind=kind, path=path)[0]


def _check_hand_semantics(prof: HandProfile, path: str) -> None:
    """Checks beyond the schema: values that are valid alone but not together."""
    import numpy as np

    for f in ("thumb", "index", "middle", "ring", "little"):
        g = getattr(prof.fingers, f)
        if not np.all(np.isfinite(g.base_mm)):
            raise ProfileError("must be finite numbers", path=path, key=f"fingers.{f}.base_mm")
    outline = np.asarray(prof.palm.outline_mm, dtype=float)
    if not np.all(np.isfinite(outline)):
        raise ProfileError("must be finite numbers", path=path, key="palm.outline_mm")


def dump_yaml(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)


def profile_to_dict(model: BaseModel) -> dict[str, Any]:
    return model.model_dump(mode="json")


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` so a crash leaves either the old or the new file, whole.

    Temp file in the same directory, fsync, ``os.replace``, then fsync the directory.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:
        dfd = os.open(p.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # pragma: no cover - some filesystems refuse directory fsync
        pass


def save_profile(model: BaseModel, path: str | os.PathLike[str]) -> None:
    """Write a profile atomically as YAML."""
    atomic_write_text(path, dump_yaml(profile_to_dict(model)))
