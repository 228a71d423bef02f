"""The benchmarks' on-disk cache of rendered front-end features: one ``.npz`` per entry, never pickle.

Rendering and measuring a motion's frames is the slow part of a benchmark, so the accuracy benches
keep the results. An entry is any nesting of lists, tuples, string-keyed dicts, numbers, strings,
``None``, numpy arrays and the front end's value types (:class:`~glovedrv.types.Features`,
:class:`~glovedrv.types.MarkerPose`, :class:`~glovedrv.types.SilhouetteFeatures`); arrays are
stored as arrays, everything else as JSON, and loading runs ``np.load(allow_pickle=False)`` -- a
planted or corrupt file can give wrong numbers, never run code. The cache lives in the user's own
cache folder (``$XDG_CACHE_HOME/glovedrv/bench``), not in a shared temporary folder.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from glovedrv.types import Features, MarkerPose, SilhouetteFeatures

TYPES: dict[str, type] = {c.__name__: c for c in (Features, MarkerPose, SilhouetteFeatures)}
_META = "__meta__"


def cache_dir(name: str) -> Path:
    """``$XDG_CACHE_HOME/glovedrv/bench/<name>`` (``~/.cache`` when unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "glovedrv" / "bench" / name


def _encode(obj: Any, arrays: dict[str, np.ndarray]) -> Any:
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        key = f"a{len(arrays)}"
        arrays[key] = obj
        return {"array": key}
    if dataclasses.is_dataclass(obj) and type(obj).__name__ in TYPES:
        return {"type": type(obj).__name__,
                "fields": {f.name: _encode(getattr(obj, f.name), arrays) for f in dataclasses.fields(obj)}}
    if isinstance(obj, (list, tuple)):
        return {"tuple" if isinstance(obj, tuple) else "list": [_encode(v, arrays) for v in obj]}
    if isinstance(obj, dict) and all(isinstance(k, str) for k in obj):
        return {"dict": {k: _encode(v, arrays) for k, v in obj.items()}}
    raise TypeError(f"cannot cache a {type(obj).__name__}")


def _decode(node: Any, arrays: Any) -> Any:
    if not isinstance(node, dict):
        return node
    if "array" in node:
        return arrays[node["array"]]
    if "type" in node:
        cls = TYPES[node["type"]]
        return cls(**{k: _decode(v, arrays) for k, v in node["fields"].items()})
    if "tuple" in node:
        return tuple(_decode(v, arrays) for v in node["tuple"])
    if "list" in node:
        return [_decode(v, arrays) for v in node["list"]]
    return {k: _decode(v, arrays) for k, v in node["dict"].items()}


def save(path: Path, data: Any) -> None:
    """Write ``data`` to ``path`` (``.npz``), replacing it whole. Each writer has its own temporary file,
    so two benches filling the same entry at once leave one whole entry, never a mix of both."""
    arrays: dict[str, np.ndarray] = {}
    meta = json.dumps(_encode(data, arrays))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays, **{_META: np.frombuffer(meta.encode("utf-8"), dtype=np.uint8)})
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load(path: Path) -> Any | None:
    """The entry at ``path``, or None when there is none or it cannot be read -- missing, truncated, not an
    ``.npz`` (it is then rebuilt)."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        return _decode(json.loads(arrays.pop(_META).tobytes().decode("utf-8")), arrays)
    except (OSError, EOFError, ValueError, KeyError, TypeError, zipfile.BadZipFile):
        return None
