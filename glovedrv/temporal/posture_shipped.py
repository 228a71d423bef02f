"""Posture models that ship in the package: the built-in profiles' models, loaded instead of built.

A model (:class:`~glovedrv.temporal.posture_model.PostureModel`) takes ~30 s of CPU to render and measure; the
built-in profiles' models are built once by ``python tools/build_models.py`` and stored under
``glovedrv/data/posture/<profile>/`` in a compact form:

- ``angles.npy``: (N, 5, 4) int16, the joint angles in steps of ``angle_step_deg`` (``model.json``), so each
  angle is within half a step (0.0025 deg) of the built one;
- ``features.npy``: (N, 5) float32 silhouette features (relative error below 1e-7);
- ``hidden_p.npy``: (5, G) float64, the tips' visibility curve (small, kept exact);
- ``model.json``: the profile geometry key the model answers for and the **fingerprint** of its build inputs
  (:func:`fingerprint`): that key plus the source of every module the build runs.

The arrays are plain ``.npy`` files, read in a few milliseconds; the angles stay int16 steps in memory (4 MB
instead of 16: :meth:`~glovedrv.temporal.posture_model.PostureModel.angle_rows` decodes the rows a frame needs).
A model whose fingerprint does not match the running code is not used: the caller builds the model as for any
other profile and logs why (tests/test_shipped_models.py fails on such a model, so a release rebuilds them).
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import json
import logging
import os
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from glovedrv.profile.models import HandProfile
from glovedrv.resources import data_path
from glovedrv.temporal.posture_model import PostureModel, build_posture_model, geometry_key

log = logging.getLogger(__name__)

FORMAT = 1
# the modules whose code decides what build_posture_model produces (besides its own source and the profile)
BUILD_MODULES = (
    "glovedrv/temporal/posture_library.py", "glovedrv/features/silhouette.py", "glovedrv/render/camera.py",
    "glovedrv/render/scene.py", "glovedrv/render/silhouette.py", "glovedrv/render/occlusion.py",
    "glovedrv/render/options.py", "glovedrv/render/aruco.py", "glovedrv/render/palm.py", "glovedrv/render/skin.py",
    "glovedrv/render/noise.py", "glovedrv/kinematics.py", "glovedrv/synergy.py", "glovedrv/limits.py",
    "glovedrv/geometry.py", "glovedrv/pose.py", "glovedrv/joints.py",
)
ANGLE_STEP_DEG = 0.005  # int16 steps: +-163 deg of range, within 0.0025 deg of the built angle


def shipped_dir() -> Path:
    """``glovedrv/data/posture``: one folder per built-in profile."""
    return data_path("posture")


def _source(rel: str) -> bytes:
    node = resources.files("glovedrv").joinpath(*Path(rel).parts[1:])
    try:
        return node.read_bytes()
    except OSError:  # no source installed: the fingerprint cannot match, the model is built
        return b"<missing>"


def fingerprint(prof: HandProfile, key: str | None = None) -> str:
    """sha256 (16 hex digits) of what a model for ``prof`` is built from: its geometry key (profile fields, library
    size, seed, version) and the source text of :func:`build_posture_model` and of :data:`BUILD_MODULES`."""
    h = hashlib.sha256((key or geometry_key_default(prof)).encode())
    h.update(_code_digest())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def _code_digest() -> bytes:
    h = hashlib.sha256(inspect.getsource(build_posture_model).encode())
    for rel in BUILD_MODULES:
        h.update(rel.encode())
        h.update(_source(rel))
    return h.digest()


def geometry_key_default(prof: HandProfile) -> str:
    """The geometry key of ``prof``'s model at the library's default size and seed."""
    from glovedrv.temporal.posture_library import LIBRARY_SEED, LIBRARY_SIZE

    return geometry_key(prof, LIBRARY_SIZE, LIBRARY_SEED)


def save_shipped(model: PostureModel, prof: HandProfile, directory: str | os.PathLike[str]) -> Path:
    """Write ``model`` (built for ``prof``) in the shipped form into ``directory``; returns it."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    steps = np.round(np.asarray(model.angles_deg, float) / ANGLE_STEP_DEG)
    if not (np.isfinite(steps).all() and np.abs(steps).max() < 2 ** 15):
        raise ValueError(f"{prof.name}: posture angles outside the int16 range of {ANGLE_STEP_DEG} deg steps")
    np.save(d / "angles.npy", steps.astype(np.int16))
    np.save(d / "features.npy", np.asarray(model.features, np.float32))
    if model.hidden_p is not None:
        np.save(d / "hidden_p.npy", np.asarray(model.hidden_p, float))
    meta = {"format": FORMAT, "profile": prof.name, "geometry": model.geometry, "angle_step_deg": ANGLE_STEP_DEG,
            "postures": int(model.angles_deg.shape[0]), "fingerprint": fingerprint(prof, model.geometry)}
    (d / "model.json").write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return d


def read_meta(directory: Path) -> dict[str, Any] | None:
    """The ``model.json`` of a shipped model folder, or None when absent / unreadable (logged)."""
    p = directory / "model.json"
    try:
        raw = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        log.warning("%s: unreadable shipped posture model (%s); ignored", p, e)
        return None
    return raw if isinstance(raw, dict) else None


def load_shipped_dir(directory: Path) -> PostureModel:
    """The model stored in ``directory`` (its angles kept as int16 steps, its features decoded to float64)."""
    meta = read_meta(directory)
    if meta is None or meta.get("format") != FORMAT:
        raise ValueError(f"{directory}: no shipped posture model of format {FORMAT}")
    step = float(meta["angle_step_deg"])
    angles = np.load(directory / "angles.npy", mmap_mode="r", allow_pickle=False)
    feats = np.load(directory / "features.npy", mmap_mode="r", allow_pickle=False)
    hp_path = directory / "hidden_p.npy"
    hp = np.load(hp_path, allow_pickle=False).astype(float) if hp_path.is_file() else None
    if angles.ndim != 3 or angles.shape[1:] != (5, 4) or feats.shape != (angles.shape[0], 5):
        raise ValueError(f"{directory}: posture arrays of shapes {angles.shape}, {feats.shape}")
    return PostureModel(np.array(angles, dtype=np.int16), feats.astype(np.float64), str(meta["geometry"]), hp, step)


def find_shipped_meta(prof: HandProfile, key: str, *, root: Path | None = None) -> Path | None:
    """The folder of the shipped model for geometry ``key`` when its fingerprint matches the running code, else
    None (a model for the key built from other code is logged: the caller then builds it, as for a new profile)."""
    base = root if root is not None else shipped_dir()
    if not base.is_dir():
        return None
    for d in sorted(p for p in base.iterdir() if p.is_dir()):
        meta = read_meta(d)
        if meta is None or meta.get("geometry") != key:
            continue
        want = fingerprint(prof, key)
        if meta.get("fingerprint") == want and meta.get("format") == FORMAT:
            return d
        log.warning("%s: the shipped posture model was built from other code (fingerprint %s, this code %s); "
                    "building it instead (python tools/build_models.py refreshes the shipped ones)",
                    d, meta.get("fingerprint"), want)
        return None
    return None


def find_shipped(prof: HandProfile, key: str, *, root: Path | None = None) -> PostureModel | None:
    """The shipped model for geometry ``key`` (:func:`find_shipped_meta`), loaded; None when there is none."""
    d = find_shipped_meta(prof, key, root=root)
    if d is None:
        return None
    try:
        return load_shipped_dir(d)
    except (OSError, ValueError, KeyError) as e:
        log.warning("%s: unreadable shipped posture model (%s); building it instead", d, e)
        return None
