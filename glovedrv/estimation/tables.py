"""Table sets: the on-disk format, validation, and the look-ups of eq. 3.1 and eq. 3.4.

A table set is a directory (docs/tables.md)::

    tables.yaml   metadata: format and version, the hand profile and a hash of its
                  geometry, normalisation and units, how it was generated
    tables.npz    the arrays, per kind K: K__keys (n,), K__area (n, na),
                  K__perimeter (n, np), K__values (n, na, np), K__counts (n, na, np)

Kinds (docs/method.md §7-9):

- ``total_flexion``: one (A, P) -> four-finger total flexion TF (0..400 pt) table
  per thumb total angle T (the key, degrees);
- ``thumb_total``: one (A, P) -> thumb total angle T (deg) table per aspect ratio.

Axes are the *cell centres*, ascending and evenly spaced, per table. ``counts`` is
the sample weight that fell in each cell; 0 marks a cell filled from its
neighbours (§7), which lowers the confidence a look-up reports.

Normalisation ``metric`` (what glovedrv generates): A in mm^2 (pixels x distance^2 /
(fx fy)), P in mm (hull pixels x distance / f) -- independent of the camera, so a
table set survives a camera switch. ``thesis``: the thesis's pixel x distance forms
(A in px mm^2, P in px mm), used by the printed reference tables.

The look-ups themselves are in :mod:`glovedrv.estimation.lookup` (re-exported here).

Loading validates everything before anything is returned (no partial loads); every
failure is a :class:`~glovedrv.errors.TableError` naming the file and the key.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import tempfile
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import numpy.typing as npt
import yaml
from pydantic import BaseModel, ConfigDict, Field

from glovedrv.bounded import read_bounded
from glovedrv.errors import ProfileError, TableError
from glovedrv.estimation.lookup import FILLED_QUALITY, FULL_COUNT, TableStack, fill_empty
from glovedrv.profile.models import HandProfile
from glovedrv.resources import data_path

log = logging.getLogger(__name__)

__all__ = ["FILLED_QUALITY", "FULL_COUNT", "TableSet", "TableStack", "fill_empty", "load_tables", "make_stack",
           "save_tables"]

Arr = npt.NDArray[np.float64]

FORMAT = "glovedrv-tables"
FORMAT_VERSION = 1
META_FILE = "tables.yaml"
ARRAYS_FILE = "tables.npz"
KINDS: dict[str, tuple[str, str]] = {  # kind -> (key name, value name)
    "total_flexion": ("thumb_total_deg", "total_flexion_pt"),
    "thumb_total": ("aspect", "thumb_total_deg"),
}
TILT_AXES = ("pitch_deg", "roll_deg")  # optional extra key axes: the wrist tilt (geometry.rotation_to_rpy_deg)
ARRAY_NAMES = ("keys", "area", "perimeter", "values", "counts")
MAX_META_BYTES = 1 << 20
MAX_ARRAY_BYTES = 64 << 20  # per array, uncompressed
MAX_TABLES = 1024
MAX_CELLS = 1024  # per axis


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class KindMeta(_Strict):
    key_axes: list[str]  # the kind's own key first, then optional tilt axes (TILT_AXES)
    key_shape: list[Annotated[int, Field(ge=1, le=MAX_TABLES)]]
    value: str
    tables: int = Field(ge=1, le=MAX_TABLES)
    area_cells: int = Field(ge=2, le=MAX_CELLS)
    perimeter_cells: int = Field(ge=2, le=MAX_CELLS)


class Units(_Strict):
    area: str
    perimeter: str
    total_flexion: str = "pt (0..400)"
    thumb_total: str = "deg"
    aspect: str = "1 (height / width)"


class TableMeta(_Strict):
    """``tables.yaml`` (docs/tables.md lists every key)."""

    format: Literal["glovedrv-tables"] = FORMAT
    format_version: Literal[1] = FORMAT_VERSION
    name: str
    hand_profile: str
    hand: Literal["right", "left"] | None = None
    geometry_hash: str | None = None
    normalisation: Literal["metric", "thesis"]
    units: Units
    kinds: dict[str, KindMeta]
    arrays_sha256: str | None = None
    # the arrays' file in the set's directory; None = tables.npz (sets written before it was named by hash)
    arrays_file: Annotated[str, Field(pattern=r"^tables(-[0-9a-f]{16})?\.npz$")] | None = None
    generated: dict[str, Any] = Field(default_factory=dict)


def geometry_hash(prof: HandProfile) -> str:
    """sha256 of everything in a hand profile that shapes its silhouettes and synergies."""
    d = prof.model_dump(mode="json")
    syn = dict(d["synergies"])
    syn.pop("source", None)
    keep = {"hand": d["hand"], "fingers": d["fingers"], "palm": d["palm"], "limits_deg": d["limits_deg"],
            "abduction_narrowing": d["abduction_narrowing"], "synergies": syn,
            "aruco_center_mm": d["markers"]["aruco"]["center_mm"]}
    coupling = {k: v for k, v in d["coupling"].items() if k != "source" and v is not None}
    if coupling:  # per-finger couplings shape the sampled poses (absent: the hash is as before)
        keep["coupling"] = coupling
    return "sha256:" + hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()


# ---------------------------------------------------------------- the set

@dataclass(frozen=True)
class TableSet:
    meta: TableMeta
    stacks: Mapping[str, TableStack]
    path: Path | None = None

    @property
    def total_flexion(self) -> TableStack | None:
        return self.stacks.get("total_flexion")

    @property
    def thumb_total(self) -> TableStack | None:
        return self.stacks.get("thumb_total")

    def feature_axes(self, sil: Any) -> tuple[float, float]:
        """(A, P) of a :class:`~glovedrv.types.SilhouetteFeatures` in this set's normalisation."""
        if self.meta.normalisation == "metric":
            return float(sil.area_mm2), float(sil.perimeter_mm)
        return float(sil.area_norm), float(sil.perimeter_norm)

    def check_profile(self, prof: HandProfile, *, strict: bool = False) -> bool:
        """True when the set was made for this profile's geometry; warn (or raise, ``strict``) otherwise."""
        where = str(self.path / META_FILE) if self.path else self.meta.name
        if self.meta.hand is not None and self.meta.hand != prof.hand:
            raise TableError(f"{where}: hand: tables are for a {self.meta.hand} hand, the profile "
                             f"{prof.name!r} is {prof.hand} (build tables for it: glovedrv tables build)")
        if self.meta.geometry_hash is not None and self.meta.geometry_hash != geometry_hash(prof):
            msg = (f"{where}: geometry_hash: tables were built for another geometry than profile {prof.name!r} "
                   f"(rebuild: glovedrv tables build --profile {prof.name})")
            if strict:
                raise TableError(msg)
            log.warning("%s", msg)
            return False
        return True


def make_stack(kind: str, key_axes: tuple[str, ...], key_grid: tuple[Arr, ...], area: Arr, perimeter: Arr,
               values: Arr, counts: Arr) -> TableStack:
    """A validated :class:`TableStack` (ValueError-free: bad input raises TableError naming the array)."""
    grid = tuple(np.atleast_1d(np.asarray(g, dtype=float)) for g in key_grid)
    mesh = np.meshgrid(*grid, indexing="ij")
    keys = np.stack([m.reshape(-1) for m in mesh], axis=-1)
    # cell values and weights are stored in single precision (save_tables); round them here so a
    # table set in memory is exactly the one a save and load gives back
    values = np.asarray(values, dtype=float).astype(np.float32)
    counts = np.asarray(counts, dtype=float).astype(np.float32)
    arrays = {"keys": keys, "area": area, "perimeter": perimeter, "values": values, "counts": counts}
    km = KindMeta(key_axes=list(key_axes), key_shape=[len(g) for g in grid], value=KINDS[kind][1],
                  tables=max(1, len(keys)), area_cells=max(2, np.shape(area)[-1]),
                  perimeter_cells=max(2, np.shape(perimeter)[-1])) if kind in KINDS else None
    _check_kind_axes(kind, list(key_axes), "<memory>")
    g2 = _check_stack(kind, {k: np.asarray(v) for k, v in arrays.items()}, "<memory>", km)
    return TableStack(kind, tuple(key_axes), g2, *(np.asarray(arrays[n], dtype=float) for n in ARRAY_NAMES[1:]))


def _err(path: str, key: str, msg: str) -> TableError:
    return TableError(f"{path}: {key}: {msg}")


def _check_kind_axes(kind: str, axes: list[str], path: str) -> None:
    if kind not in KINDS:
        raise _err(path, f"kinds.{kind}", f"unknown kind (expected {', '.join(KINDS)})")
    if not axes or axes[0] != KINDS[kind][0] or len(set(axes)) != len(axes) or not set(axes[1:]) <= set(TILT_AXES):
        raise _err(path, f"kinds.{kind}.key_axes", f"must be [{KINDS[kind][0]}] optionally followed by "
                   f"{' and/or '.join(TILT_AXES)}, got {axes}")


def _check_stack(kind: str, arr: Mapping[str, np.ndarray], path: str, km: KindMeta) -> tuple[Arr, ...]:
    """Validate one kind's arrays against its metadata; returns the key grid (one array per axis)."""
    for name in ARRAY_NAMES:
        a = arr[name]
        if a.dtype.kind not in "fiu":
            raise _err(path, f"{kind}__{name}", f"must be numeric, got dtype {a.dtype}")
        if not np.all(np.isfinite(a)):
            raise _err(path, f"{kind}__{name}", "contains NaN or infinite values (regenerate the table set)")
    keys, area, per, val, cnt = (arr[n] for n in ARRAY_NAMES)
    shape = tuple(km.key_shape)
    d = len(km.key_axes)
    if len(shape) != d:
        raise _err(path, f"kinds.{kind}.key_shape", f"has {len(shape)} entries for {d} key axes")
    n = int(np.prod(shape))
    if n > MAX_TABLES:
        raise _err(path, f"kinds.{kind}.key_shape", f"{n} tables is over the limit of {MAX_TABLES}")
    if keys.shape != (n, d):
        raise _err(path, f"{kind}__keys", f"must have shape {(n, d)} (key_shape {list(shape)}), got {keys.shape}")
    cube = keys.reshape(*shape, d)
    grid = []
    for ax in range(d):
        g = np.moveaxis(cube[..., ax], ax, 0).reshape(shape[ax], -1)
        if not np.all(g == g[:, :1]):
            raise _err(path, f"{kind}__keys", f"key axis {km.key_axes[ax]} does not form a grid")
        g = g[:, 0].astype(float)
        if len(g) > 1 and not np.all(np.diff(g) > 0):
            raise _err(path, f"{kind}__keys", f"key axis {km.key_axes[ax]} must be strictly increasing")
        grid.append(g)
    if area.ndim != 2 or per.ndim != 2 or area.shape[0] != n or per.shape[0] != n:
        raise _err(path, f"{kind}__area", f"area/perimeter must be ({n}, cells), got {area.shape}, {per.shape}")
    na, np_ = area.shape[1], per.shape[1]
    if not (2 <= na <= MAX_CELLS and 2 <= np_ <= MAX_CELLS):
        raise _err(path, f"{kind}__area", f"each axis needs 2..{MAX_CELLS} cells, got {na} x {np_}")
    for name, a in (("values", val), ("counts", cnt)):
        if a.shape != (n, na, np_):
            raise _err(path, f"{kind}__{name}", f"must have shape {(n, na, np_)}, got {a.shape}")
    for name, ax_arr in (("area", area), ("perimeter", per)):
        dd = np.diff(ax_arr, axis=1)
        if not np.all(dd > 0) or not np.allclose(dd, dd[:, :1], rtol=1e-6, atol=0.0):
            raise _err(path, f"{kind}__{name}", "cell centres must be strictly increasing and evenly spaced")
    if np.any(cnt < 0):
        raise _err(path, f"{kind}__counts", "must be >= 0")
    if (km.tables, km.area_cells, km.perimeter_cells) != (n, na, np_):
        raise _err(path, f"kinds.{kind}", f"says {km.tables} x {km.area_cells} x {km.perimeter_cells} tables, "
                   f"the arrays are {n} x {na} x {np_}")
    return tuple(grid)


def load_tables(directory: str | os.PathLike[str], profile: HandProfile | None = None, *,
                strict: bool = False) -> TableSet:
    """Load and validate a table set directory; with ``profile``, check it fits (see TableSet.check_profile)."""
    d = Path(directory)
    meta_p = d / META_FILE
    if not d.is_dir():
        raise TableError(f"{d}: not a table-set directory (build one: glovedrv tables build)")
    if not meta_p.exists():
        raise TableError(f"{meta_p}: file not found (a table set needs {META_FILE} and its arrays file)")
    meta = _validate_meta(_read_meta(meta_p), str(meta_p))
    arr_p = d / (meta.arrays_file or ARRAYS_FILE)
    if not arr_p.is_file():
        raise TableError(f"{arr_p}: file not found ({META_FILE} names it; rebuild the table set)")
    arrays = _read_npz(arr_p, meta)
    if meta.arrays_sha256 is not None:
        digest = _sha256_file(arr_p)
        if digest != meta.arrays_sha256:
            raise _err(str(meta_p), "arrays_sha256", f"does not match {arr_p.name} (a partial write? rebuild "
                       "the table set)")
    stacks = {}
    for kind, km in meta.kinds.items():
        sub = {n: arrays[f"{kind}__{n}"] for n in ARRAY_NAMES}
        grid = _check_stack(kind, sub, str(arr_p), km)
        stacks[kind] = TableStack(kind, tuple(km.key_axes), grid,
                                  *(np.asarray(sub[n], dtype=float) for n in ARRAY_NAMES[1:]))
    ts = TableSet(meta, stacks, d)
    if profile is not None:
        ts.check_profile(profile, strict=strict)
    return ts


def _read_meta(meta_p: Path) -> Any:
    """The parsed ``tables.yaml``: at most MAX_META_BYTES from a regular file (a FIFO, a device or
    ``/dev/zero`` is refused without reading; :func:`glovedrv.bounded.read_bounded`)."""
    data = read_bounded(meta_p, MAX_META_BYTES, lambda msg: TableError(f"{meta_p}: {msg} (not a table-set "
                                                                        "metadata file)"))
    from glovedrv.profile.io import safe_load

    try:
        return safe_load(data.decode("utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError, RecursionError) as e:
        raise TableError(f"{meta_p}: unreadable YAML ({(str(e) or type(e).__name__).splitlines()[0]})") from None


def _validate_meta(raw: Any, path: str) -> TableMeta:
    if not isinstance(raw, dict):
        raise TableError(f"{path}: expected a mapping of keys at the top level")
    if raw.get("format") not in (None, FORMAT):
        raise _err(path, "format", f"is {raw.get('format')!r}, not {FORMAT!r}")
    if "format_version" in raw and raw["format_version"] != FORMAT_VERSION:
        raise _err(path, "format_version", f"is {raw['format_version']!r}; this glovedrv reads version "
                   f"{FORMAT_VERSION} (rebuild the tables with this version)")
    try:
        from glovedrv.profile.io import validate

        meta = validate(TableMeta, raw, path=path)
    except ProfileError as e:
        raise TableError(str(e)) from None
    for kind, km in meta.kinds.items():
        _check_kind_axes(kind, km.key_axes, path)
        if km.value != KINDS[kind][1]:
            raise _err(path, f"kinds.{kind}.value", f"must be {KINDS[kind][1]!r}, got {km.value!r}")
    if not meta.kinds:
        raise _err(path, "kinds", "no tables listed")
    return meta


def _read_npz(p: Path, meta: TableMeta) -> dict[str, np.ndarray]:
    expected = {f"{k}__{n}" for k in meta.kinds for n in ARRAY_NAMES}
    try:
        with zipfile.ZipFile(p) as zf:
            infos = {i.filename.removesuffix(".npy"): i for i in zf.infolist()}
            for name, info in infos.items():
                if info.file_size > MAX_ARRAY_BYTES:
                    raise _err(str(p), name, f"array of {info.file_size} bytes is over the "
                               f"{MAX_ARRAY_BYTES}-byte limit")
                if name in expected:
                    _check_npy_header(zf, info, str(p), name)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError) as e:
        raise TableError(f"{p}: not a valid .npz archive ({type(e).__name__}; rebuild the table set)") from None
    missing = sorted(expected - set(infos))
    if missing:
        raise _err(str(p), missing[0], "array missing (the table set is incomplete; rebuild it)")
    extra = sorted(set(infos) - expected)
    if extra:
        raise _err(str(p), extra[0], "unexpected array (not listed under kinds in tables.yaml)")
    try:
        with np.load(p, allow_pickle=False) as z:
            return {name: z[name] for name in expected}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as e:  # a corrupted archive
        raise TableError(f"{p}: cannot read arrays ({e}; rebuild the table set)") from None


def _check_npy_header(zf: zipfile.ZipFile, info: zipfile.ZipInfo, path: str, name: str) -> None:
    """The .npy header's own size claim, checked before numpy allocates for it (the zip's may lie)."""
    fmt = np.lib.format
    try:
        with zf.open(info) as fh:
            version = fmt.read_magic(fh)
            read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
            shape, _fortran, dtype = read(fh)
    except Exception as e:  # noqa: BLE001 - numpy's header parser raises many kinds on hostile input
        raise _err(path, name, f"not a valid .npy array ({type(e).__name__}: {e})".splitlines()[0]) from None
    nbytes = int(np.prod(shape, dtype=object)) * max(int(dtype.itemsize), 1)
    if dtype.hasobject or nbytes > MAX_ARRAY_BYTES:
        raise _err(path, name, f"array {tuple(shape)} of {dtype} is not a table array (limit "
                   f"{MAX_ARRAY_BYTES} bytes, numbers only)")


def _sha256_file(p: Path) -> str:
    h = hashlib.sha256()
    with open(p, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return "sha256:" + h.hexdigest()


def arrays_path(directory: str | os.PathLike[str]) -> Path:
    """The arrays file a table-set directory's metadata names (``tables.npz`` when it names none)."""
    d = Path(directory)
    raw = _read_meta(d / META_FILE)
    name = raw.get("arrays_file") if isinstance(raw, dict) else None
    return d / (name if isinstance(name, str) else ARRAYS_FILE)


def save_tables(ts: TableSet, directory: str | os.PathLike[str]) -> Path:
    """Write a table set so that a crash at any moment leaves the old set or the new one, whole.

    The arrays go to a new file named by their hash (``tables-<sha>.npz``); then ``tables.yaml``,
    which names that file and carries its hash, is replaced atomically: that rename is the commit
    point. Arrays files the metadata no longer names are removed afterwards.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    kinds = {}
    for kind, st in ts.stacks.items():
        for n in ARRAY_NAMES:
            # cell values and weights in single precision (1e-5 of a degree; halves the file; make_stack
            # already rounded them), axes exact
            dt = np.float32 if n in ("values", "counts") else np.float64
            arrays[f"{kind}__{n}"] = np.asarray(getattr(st, n), dtype=dt)
        kinds[kind] = _kind_meta(st)
    fd, tmp = tempfile.mkstemp(prefix=".tables.", suffix=".npz.tmp", dir=d)
    try:
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; a table set is not secret
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
            fh.flush()
            os.fsync(fh.fileno())
        digest = _sha256_file(Path(tmp))
        name = f"tables-{digest.removeprefix('sha256:')[:16]}.npz"
        os.replace(tmp, d / name)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    meta = ts.meta.model_copy(update={"kinds": kinds, "arrays_sha256": digest, "arrays_file": name})
    from glovedrv.profile.io import atomic_write_text, dump_yaml

    atomic_write_text(d / META_FILE, dump_yaml(meta.model_dump(mode="json")))
    for old in [*d.glob("tables-*.npz"), d / ARRAYS_FILE]:
        if old.name != name:
            old.unlink(missing_ok=True)
    return d


def build_meta(name: str, prof: HandProfile | None, normalisation: str, generated: Mapping[str, Any],
               kinds: Mapping[str, TableStack]) -> TableMeta:
    units = (Units(area="mm2", perimeter="mm") if normalisation == "metric"
             else Units(area="px mm2 (pixel count x distance_mm^2)", perimeter="px mm (hull px x distance_mm)"))
    km = {k: _kind_meta(s) for k, s in kinds.items()}
    return TableMeta(name=name, hand_profile=prof.name if prof else name, hand=prof.hand if prof else None,
                     geometry_hash=geometry_hash(prof) if prof else None,
                     normalisation=normalisation,  # type: ignore[arg-type]
                     units=units, kinds=km, generated=_plain(dict(generated)))


def _kind_meta(st: TableStack) -> KindMeta:
    n_t, na, np_ = st.shape
    return KindMeta(key_axes=list(st.key_axes), key_shape=list(st.key_shape), value=KINDS[st.kind][1],
                    tables=n_t, area_cells=na, perimeter_cells=np_)


def _plain(x: Any) -> Any:
    """numpy scalars/arrays -> plain YAML-safe Python values."""
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def find_tables(hand: HandProfile, explicit: str | Path | None = None, *,
                profile_dir: str | Path | None = None) -> TableSet | None:
    """The table set for ``hand``: ``explicit`` (must load), else the profile's ``tables`` key
    (relative to ``profile_dir``), else the user store's ``tables/<name>/``, else the built-in
    set shipped for the default profiles (``glovedrv/data/tables/<name>/``). None if none exists."""
    if explicit is not None:
        return load_tables(explicit, hand)
    cands: list[Path] = []
    if hand.tables:
        p = Path(hand.tables).expanduser()
        if p.is_absolute():
            cands.append(p)
        elif profile_dir is not None:  # a relative key without the profile's directory cannot be resolved
            cands.append(Path(profile_dir) / p)
    try:
        from glovedrv.profile.store import ProfileStore

        cands.append(ProfileStore().table_dir(hand.name))
    except Exception:  # noqa: BLE001 - a name the store refuses just has no stored tables
        pass
    cands.append(data_path("tables", hand.name))
    for c in cands:
        if (c / "tables.yaml").is_file():
            try:
                return load_tables(c, hand)
            except TableError as e:
                log.warning("%s", e)
    return None
