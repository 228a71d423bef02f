"""The posture prior's model: the rendered library (angles + silhouette features), its cache and build.

Split from :mod:`glovedrv.temporal.posture` (which re-exports every name here): the library's postures
come from :mod:`glovedrv.temporal.posture_library`; this module renders them at random wrists, measures
the front end's silhouette features, adds the tips' visibility curve, and caches the result per profile
geometry in ``$XDG_CACHE_HOME/glovedrv/posture`` (docs/temporal.md, "Beyond the thesis: the posture prior").
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import threading
import time
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.temporal.posture_library import (
    FAMILY_SHARES,
    GESTURE_SCATTER_DEG,
    LIBRARY_SEED,
    LIBRARY_SIZE,
    VISIBILITY_SAMPLE,
    flexion_share_pct,
    grasp_library,
    hidden_curve,
    tip_visibility,
)
from glovedrv.temporal.posture_trees import TreeSet

log = logging.getLogger(__name__)

Arr = npt.NDArray[np.float64]

RENDER_SIZE = (320, 240)
FEATURES = ("area_mm2", "perimeter_mm", "aspect", "roll_deg", "pitch_deg")


@dataclass(frozen=True)
class PostureModel:
    """Rendered posture samples: ``angles_deg`` (N, 5, 4) and ``features`` (N, 5) in :data:`FEATURES` order.

    ``hidden_p``: (5, len(:data:`HIDDEN_GRID_PCT`)) probability that a finger's tip is hidden in the
    rendered view at each grid flexion (None in models saved before it existed: no hidden conditioning).
    ``angles``: the angles as stored: degrees (float64), or with ``angle_step_deg`` > 0 int16 steps of that
    size (a shipped model, :mod:`glovedrv.temporal.posture_shipped`: a quarter of the memory);
    :attr:`angles_deg` and :meth:`angle_rows` give degrees either way.
    """

    angles: npt.NDArray[np.float64] | npt.NDArray[np.int16]
    features: Arr
    geometry: str = ""
    hidden_p: Arr | None = None
    angle_step_deg: float = 0.0

    @property
    def angles_deg(self) -> Arr:
        """(N, 5, 4) degrees (decoded into a new array when stored as steps)."""
        if self.angle_step_deg:
            return self.angles.astype(np.float64) * self.angle_step_deg
        return self.angles  # type: ignore[return-value]

    def angle_rows(self, idx: npt.NDArray[np.intp], cols: npt.NDArray[np.intp]) -> Arr:
        """(len(idx), len(cols)) degrees: postures ``idx``, flat joint columns ``cols`` (finger row * 4 + joint)."""
        got = self.angles.reshape(-1, 20)[idx[:, None], cols]
        return got.astype(np.float64) * self.angle_step_deg if self.angle_step_deg else got

    def __len__(self) -> int:
        return int(self.angles.shape[0])

    def save(self, path: str | os.PathLike[str]) -> None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.stem}.{os.getpid()}.tmp.npz")  # per process: concurrent savers never collide
        extra = {} if self.hidden_p is None else {"hidden_p": self.hidden_p}
        np.savez_compressed(tmp, angles_deg=self.angles_deg, features=self.features, geometry=self.geometry,
                            **extra)
        os.replace(tmp, p)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> PostureModel:
        with np.load(path, allow_pickle=False) as z:
            hp = np.asarray(z["hidden_p"], float) if "hidden_p" in z.files else None
            return cls(np.asarray(z["angles_deg"], float), np.asarray(z["features"], float), str(z["geometry"]), hp)

def geometry_key(prof: HandProfile, n: int, seed: int, limit_shares: tuple[float, float] = (0.0, 0.0),
                 family_shares: Sequence[float] = FAMILY_SHARES) -> str:
    d = prof.model_dump(mode="json")
    keep = {k: d[k] for k in ("hand", "fingers", "palm", "limits_deg", "abduction_narrowing")}
    keep["synergies"] = {k: v for k, v in d["synergies"].items() if k != "source"}
    keep["aruco"] = d["markers"]["aruco"]["center_mm"]
    keep["tips"] = d["markers"].get("tips")  # the marker size sets which tips the visibility curve hides
    coupling = {k: v for k, v in d["coupling"].items() if k != "source" and v is not None}
    if coupling:  # per-finger couplings shape the library (absent: the key is as before)
        keep["coupling"] = coupling
    # bump when grasp_library or the model changes (5: the gesture family and the visibility curve)
    keep["n"], keep["seed"], keep["v"] = n, seed, 5
    keep["family_shares"] = [float(v) for v in family_shares]
    keep["gesture_scatter_deg"] = GESTURE_SCATTER_DEG
    if any(limit_shares):
        keep["limit_shares"] = [float(v) for v in limit_shares]
    return hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()[:16]


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "glovedrv" / "posture"


class BuildCancelled(Exception):
    """A posture-model build (or the wait for one) was told to stop: its pipeline closed, or shutdown."""


def check_cancelled(stop: threading.Event | None) -> None:
    """Raise :class:`BuildCancelled` when ``stop`` is set (the build's cancellation points call this)."""
    if stop is not None and stop.is_set():
        raise BuildCancelled()


def build_posture_model(prof: HandProfile, camera: CameraProfile, n: int = LIBRARY_SIZE, seed: int = LIBRARY_SEED,
                        chunk: int = 250, stop: threading.Event | None = None,
                        limit_shares: tuple[float, float] = (0.0, 0.0),
                        family_shares: Sequence[float] = FAMILY_SHARES,
                        progress: Callable[[int], None] | None = None) -> PostureModel:
    """Render and measure ``n`` library postures at random wrists (a few seconds per 10 000).

    ``stop``: checked before every posture is measured (a fraction of a second apart at most, since a
    chunk's silhouettes render in one batch); when set, :class:`BuildCancelled` is raised.
    ``progress``: called with the number of postures done after each chunk (a progress bar).
    """
    from glovedrv.features.silhouette import silhouette_features
    from glovedrv.pose import WristPose
    from glovedrv.render import RenderOptions, SyntheticCamera

    angles = grasp_library(prof, n, seed, limit_shares, family_shares)
    rng = np.random.default_rng(seed + 1)
    rot = np.column_stack([rng.uniform(-30, 30, n), rng.uniform(-30, 30, n), rng.uniform(-30, 30, n)])
    dist = rng.uniform(250.0, 500.0, n)
    off = rng.uniform(-0.12, 0.12, (n, 2)) * dist[:, None]
    sc = SyntheticCamera(prof, camera, RenderOptions(markers=True))
    lens = sc.lens_for(RENDER_SIZE)
    centre = np.asarray(prof.markers.aruco.center_mm, dtype=float)
    feats = np.full((n, len(FEATURES)), np.nan)
    for s in range(0, n, chunk):
        check_cancelled(stop)
        idx = range(s, min(s + chunk, n))
        wrists = [WristPose((float(off[i, 0]), float(off[i, 1]), float(dist[i])), tuple(rot[i].tolist()))
                  for i in idx]
        masks = sc.render_silhouettes(angles[s:s + len(idx)], wrists, RENDER_SIZE)
        for j, i in enumerate(idx):
            check_cancelled(stop)
            w = wrists[j]
            f = silhouette_features(masks[j], w.rotation_matrix(), w.position_mm, centre, lens.fx, lens.fy,
                                    lens.cx, lens.cy)
            feats[i] = (f.area_mm2, f.perimeter_mm, f.aspect, rot[i, 0], rot[i, 1])
        if progress is not None:
            progress(len(idx))
    ok = np.all(np.isfinite(feats), axis=1) & (feats[:, 0] > 0)
    check_cancelled(stop)
    m = min(VISIBILITY_SAMPLE, n)  # the library's order is random: its first postures are a fair sample
    sample = [WristPose((float(off[i, 0]), float(off[i, 1]), float(dist[i])), tuple(rot[i].tolist()))
              for i in range(m)]
    rendered = sc.rendered_angles(angles)
    curve = hidden_curve(flexion_share_pct(rendered[:m], prof), tip_visibility(sc, rendered[:m], sample, RENDER_SIZE))
    return PostureModel(rendered[ok], feats[ok], geometry_key(prof, n, seed, limit_shares, family_shares), curve)


def posture_model_for(prof: HandProfile, camera: CameraProfile, *, n: int = LIBRARY_SIZE, seed: int = LIBRARY_SEED,
                      cache_dir: str | os.PathLike[str] | None = None,
                      stop: threading.Event | None = None,
                      progress: Callable[[int], None] | None = None) -> PostureModel:
    """The cached model for this profile geometry (built and cached on first use; ``progress`` as in
    :func:`build_posture_model`, called only when it is built).

    One build per process and file: concurrent callers (several pipelines starting at
    once) wait for the first one's result instead of rendering the library again. ``stop`` also
    ends that wait (:class:`BuildCancelled`). A model is kept in memory only while a strategy uses
    it: once the last one is gone (a reload to another geometry), it and its k-d trees are freed.
    """
    key = geometry_key(prof, n, seed)
    path = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = path / f"{prof.name}-{key}.npz"
    while not _BUILD_LOCK.acquire(timeout=0.05):
        check_cancelled(stop)
    try:
        model = _MODELS.get(path)
        if model is None:
            model = _load_or_build(prof, camera, path, n, seed, stop, progress)
            _MODELS[path] = model
    finally:
        _BUILD_LOCK.release()
    return model


def trees_for(model: PostureModel) -> TreeSet:
    """The k-d trees of ``model`` (filled by the strategies), one set per model and process, freed with it."""
    with _BUILD_LOCK:
        trees = _TREES.get(id(model))
        if trees is None:
            trees = _TREES[id(model)] = TreeSet()
            weakref.finalize(model, _drop_trees, id(model))
    return trees


def trees_in_memory() -> dict[str, float | int]:
    """The posture k-d trees this process holds (``glovedrv status``): how many, their MiB, and the MiB budget they
    keep to (per model: a reload to a new geometry frees the old model's set). Never waits for a build (which
    holds the build lock for its whole run): the set of models is copied as it stands."""
    sets = list(_TREES.copy().values())
    return {"trees": sum(len(t) for t in sets), "mib": round(sum(t.nbytes() for t in sets) / 2 ** 20, 1),
            "budget_mib": round(sum(t.budget_bytes for t in sets) / 2 ** 20, 1)}


def _drop_trees(key: int) -> None:
    trees = _TREES.pop(key, None)
    if trees is not None:
        trees.stop()


_BUILD_LOCK = threading.Lock()
_MODELS: weakref.WeakValueDictionary[Path, PostureModel] = weakref.WeakValueDictionary()
_TREES: dict[int, TreeSet] = {}  # id(model) -> k-d trees by answered fingers


def is_cached(prof: HandProfile, *, n: int = LIBRARY_SIZE, seed: int = LIBRARY_SEED,
              cache_dir: str | os.PathLike[str] | None = None) -> bool:
    """Whether :func:`posture_model_for` would load (not build) the model: in memory, shipped with the package
    (fingerprint matching this code) or in the cache."""
    key = geometry_key(prof, n, seed)
    path = (Path(cache_dir) if cache_dir is not None else default_cache_dir()) / f"{prof.name}-{key}.npz"
    if path in _MODELS or path.is_file():
        return True
    from glovedrv.temporal.posture_shipped import find_shipped_meta

    return find_shipped_meta(prof, key) is not None


@dataclass
class BuildProgress:
    """A posture-model build in progress (``glovedrv status`` shows it; the log gets a line every tenth)."""

    profile: str
    total: int
    done: int = 0
    started_s: float = 0.0
    ended: threading.Event = field(default_factory=threading.Event)  # set when the build returns or raises

    def as_dict(self) -> dict[str, object]:
        pct = 100.0 * self.done / self.total if self.total else 0.0
        return {"profile": self.profile, "done": self.done, "total": self.total, "percent": round(pct, 1),
                "elapsed_s": round(time.monotonic() - self.started_s, 1)}


_BUILDS: dict[str, BuildProgress] = {}  # profile name -> its build in progress


def builds_in_progress() -> list[dict[str, object]]:
    """The posture-model builds running in this process, with their progress."""
    return [b.as_dict() for b in list(_BUILDS.values())]


def wait_builds(timeout_s: float) -> bool:
    """Wait at most ``timeout_s`` for the builds in progress to end (after their ``stop`` was set); False if one
    is still running."""
    end = time.monotonic() + timeout_s
    return all(b.ended.wait(max(0.0, end - time.monotonic())) for b in list(_BUILDS.values()))


def _load_or_build(prof: HandProfile, camera: CameraProfile, path: Path, n: int, seed: int,
                   stop: threading.Event | None, progress: Callable[[int], None] | None = None) -> PostureModel:
    from glovedrv.temporal.posture_shipped import find_shipped

    shipped = find_shipped(prof, geometry_key(prof, n, seed))
    if shipped is not None:
        return shipped
    if path.is_file():
        try:
            return PostureModel.load(path)
        except (OSError, ValueError, KeyError) as e:
            log.warning("%s: unreadable posture model (%s); rebuilding", path, e)
    log.info("building the posture model for %s once (%d postures, about 30 s on 2 cores; later runs load it "
             "from %s); hidden fingers use the tables' estimate until it is ready", prof.name, n, path)
    state = _BUILDS[prof.name] = BuildProgress(prof.name, n, 0, time.monotonic())
    tenth = max(n // 10, 1)

    def step(k: int) -> None:
        before = state.done
        state.done += k
        if state.done // tenth > before // tenth and state.done < n:
            log.info("posture model for %s: %d %% (%d of %d postures, %.0f s)", prof.name, 100 * state.done // n,
                     state.done, n, time.monotonic() - state.started_s)
        if progress is not None:
            progress(k)

    try:
        model = build_posture_model(prof, camera, n, seed, stop=stop, progress=step)
    finally:
        _BUILDS.pop(prof.name, None)
        state.ended.set()
    log.info("posture model for %s ready after %.0f s", prof.name, time.monotonic() - state.started_s)
    try:
        model.save(path)
    except OSError as e:
        log.warning("%s: cannot cache the posture model (%s)", path, e)
    return model
