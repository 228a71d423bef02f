"""Beyond the thesis: a prior over whole-hand postures, conditioned on the silhouette and the visible fingers.

The thesis gives every hidden finger the same share of the table's total flexion and then the
grasp synergy's joints (docs/method.md §7, §10-11), so neighbouring fingers that differ, and poses the
synergies do not describe, come out wrong; and a table cell holds the mean of very different poses.
This strategy replaces the equal split with a conditional expectation under a learned prior.

**The prior** (:mod:`glovedrv.temporal.posture_library`): synthetic whole-hand postures from
parametric grasp families and gestures (none of them a benchmark keyframe), and how likely each
would hide each fingertip.

**The model** (:class:`PostureModel`, :func:`build_posture_model`): each posture is rendered as a
silhouette by the synthetic camera at a random wrist (tilt, distance, offset as the table generator
draws them) and measured with the front end's ``silhouette_features``: metric area, hull perimeter,
aspect, plus the wrist's roll and pitch. The first :data:`VISIBILITY_SAMPLE` postures' tip markers are
ray-cast as the renderer's ground truth does, giving ``hidden_p``: P(tip hidden | the finger's flexion)
per finger (:func:`hidden_curve`). Built once per profile geometry and cached (``.npz``).

**The estimate** (:meth:`PostureStrategy.estimate`): the query is the frame's (A, P, aspect, roll,
pitch) and the flexion and abduction of every finger whose tip was seen and solved this frame (thumb:
total angle and CM radial), each scaled by a tolerance, and for every other finger whether its tip was
seen (a hidden tip asks for a posture whose P(tip hidden) is at least :data:`HIDDEN_SATURATION`: an
extended finger, which would show its tip, is no answer for a hidden one); the ``k`` nearest postures
(a KD-tree per set of seen fingers, built on first use) give the hidden fingers' joints as their Gaussian-weighted mean,
corrected to first order by a weighted ridge regression on the neighbours (local linear) -- each
finger its own, correlated with the visible ones, not an equal split. Where the library is sparse
around the query (nearest posture ``d`` tolerance units away), the answer is blended with a fallback
strategy (the table's equal split) with weight ``exp(-d^2 / (2 dense_distance^2))`` on the prior.
Source ``posture``; confidence from the neighbours' spread and that weight.

**Saturation** (:meth:`PostureStrategy.saturation`): past about PIP 80 on the synergies the dorsal silhouette
stops changing, so there a prior decides the flexion. The table sets built with the fist prior of saturated
cells (glovedrv/estimation/tablegen.py, docs/estimation.md) answer a clenched fist there; the library has no
such prior (its neighbours of a fist silhouette spread from half bent to clenched, median ~25 pt TF low). When
both readings put the frame past :func:`glovedrv.estimation.tablegen.saturation_flexion_pt` of the table set's
own generation settings -- the table's total flexion and the prior's answer (the neighbours' weighted median of
four-finger flexion) -- the hidden long fingers take the table's answer (source ``table``,
``extra["posture"] = "saturated"``). A finger not seen since the start or the last cut (the combiner's
``ctx.never_seen``: every unrelated still) has no history to guard against the table's over-reading, and
defers on the table's reading alone (``defer_unseen``). Table sets without the fist prior never defer
(docs/temporal.md).
"""

from __future__ import annotations

import atexit
import logging
import math
import threading
import time
import weakref
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer, OcclusionStrategy
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.joints import CM_PALMAR, CM_RADIAL, DIP, MP_ABD, MP_FLEX, PIP, T_IP, T_MP
from glovedrv.limits import JointLimits
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.synergy import finger_flexion_pct, total_flexion_pt
from glovedrv.temporal.knn_cache import CoherentKnn
from glovedrv.temporal.posture_library import (
    FAMILY_NAMES,
    FAMILY_SHARES,
    GESTURE_SCATTER_DEG,
    HIDDEN_GRID_PCT,
    LIBRARY_SEED,
    LIBRARY_SIZE,
    LIMIT_SHARES,
    VISIBILITY_SAMPLE,
    VISIBLE_FRACTION,
    flexion_share_pct,
    grasp_library,
    hidden_curve,
    library_families,
    tip_visibility,
)
from glovedrv.temporal.posture_model import (
    FEATURES,
    RENDER_SIZE,
    BuildCancelled,
    PostureModel,
    build_posture_model,
    default_cache_dir,
    geometry_key,
    posture_model_for,
    trees_for,
)
from glovedrv.temporal.posture_trees import ColumnBlocks, ColumnStore, TreeSet
from glovedrv.temporal.util import fast_replace

log = logging.getLogger(__name__)

# the library's and the model's names are part of this module's API (they lived here first)
__all__ = [
    "BuildCancelled",
    "FAMILY_NAMES",
    "FAMILY_SHARES",
    "FEATURES",
    "GESTURE_SCATTER_DEG",
    "HIDDEN_GRID_PCT",
    "LIBRARY_SEED",
    "LIBRARY_SIZE",
    "LIMIT_SHARES",
    "PostureModel",
    "RENDER_SIZE",
    "VISIBILITY_SAMPLE",
    "VISIBLE_FRACTION",
    "build_posture_model",
    "default_cache_dir",
    "flexion_share_pct",
    "geometry_key",
    "grasp_library",
    "hidden_curve",
    "library_families",
    "posture_model_for",
    "tip_visibility",
    "SATURATION_RULES",
    "TOL",
    "PostureStrategy",
]

Arr = npt.NDArray[np.float64]

# query tolerances: relative for area / perimeter (log scale), absolute for the rest
TOL = {"log_area": 0.04, "log_perimeter": 0.03, "aspect": 0.08, "roll_deg": 8.0, "pitch_deg": 8.0,
       "finger_flex_pct": 6.0, "finger_abd_deg": 5.0, "thumb_total_deg": 15.0, "thumb_radial_deg": 10.0,
       "hidden_p": 0.075}
# a posture that hides the tip at least one time in four is as good as any for a hidden tip: P(hidden)
# enters the query capped here, so it rules out extended fingers without pulling hidden ones toward a fist
# (the front end also misses tips the renderer shows in part)
HIDDEN_SATURATION = 0.25
# when the hidden long fingers take the fallback table's fist-prior answer (PostureStrategy.defer_saturated):
# "both" (default) the table's reading and the prior's own answer are past the tables' saturation point,
# "table" the table's reading alone, "off" never (ablations)
SATURATION_RULES = ("both", "table", "off")
# the trees a live stream builds first (prebuild: from the daemon's warm-up on, while its source opens), in this
# order, as many as the memory budget holds: the four fingers' tips hidden and the thumb's seen (a fist), no tip
# seen, only the index and middle tips seen (27.5 of the 32 MiB). Every tip seen needs no tree: no finger is left
# for the prior. A set of tips met later is answered by brute force for a few frames, then gets its tree in the
# background in place of the least recently used one, so memory stays flat while streaming
PREFETCH: tuple[tuple[int, ...], ...] = ((0,), (), (1, 2))


def _weighted_median(values: Arr, w: Arr) -> Arr:
    """Per column of ``values`` (k, C), the weighted median under weights ``w`` (k,) summing to 1: the
    first value, in sorted order, where the cumulative weight reaches one half."""
    order = np.argsort(values, axis=0)
    pick = np.argmax(np.cumsum(w[order], axis=0) >= 0.5, axis=0)
    cols = np.arange(values.shape[1])
    return values[order[pick, cols], cols]


def _columns(base: Arr, per: list[Arr], hidden: list[Arr] | None, answered: tuple[int, ...],
             store: ColumnStore | None = None) -> ColumnBlocks:
    """The k-d tree's data for a set of answered fingers: base features, the answered fingers' columns,
    then (when the model has a visibility curve) the other fingers' P(hidden) columns (``store``: one holding
    them all, for the brute force)."""
    cols = [base, *(per[r] for r in answered)]
    if hidden is not None:
        cols += [hidden[r] for r in range(5) if r not in answered]
    return ColumnBlocks(cols, store)


def _store(base: Arr, per: list[Arr], hidden: list[Arr] | None) -> ColumnStore:
    """Every block :func:`_columns` may use, finger by finger (its answered columns, then its P(hidden) column)."""
    blocks = [base]
    for r in range(5):
        blocks += [per[r]] + ([hidden[r]] if hidden is not None else [])
    return ColumnStore(blocks)


class PostureStrategy:
    """Hidden fingers as the k-nearest-postures mean given the silhouette, the wrist and the answered fingers.

    ``fallback``: the strategy blended in where the library is sparse (and answering while the model loads):
    a strategy object, or the name of one of the pipeline's registered strategies (``ctx.strategies``; the
    registered ``posture`` uses ``"table"``); None: the prior alone."""

    name = "posture"

    def __init__(self, prof: HandProfile, model: PostureModel | None = None, *, camera: CameraProfile | None = None,
                 k: int = 64, local_linear: bool = True, ridge: float = 1.0,
                 fallback: OcclusionStrategy | str | None = None,
                 dense_distance: float = 1.5, aggregate: str = "median", defer_saturated: str = "both",
                 defer_unseen: str = "table") -> None:
        if model is None and camera is None:
            raise ValueError("PostureStrategy needs a PostureModel or a camera profile to build one")
        self.prof = prof
        self.camera = camera
        self.limits = JointLimits.from_profile(prof)
        self.k = int(k)
        self.local_linear, self.ridge = bool(local_linear), float(ridge)
        self.fallback, self.dense_distance = fallback, float(dense_distance)
        if aggregate not in ("mean", "median"):
            raise ValueError(f"aggregate must be 'mean' or 'median', got {aggregate!r}")
        self.aggregate = aggregate
        if defer_saturated not in SATURATION_RULES:
            raise ValueError(f"defer_saturated must be one of {', '.join(SATURATION_RULES)}, got {defer_saturated!r}")
        if defer_unseen not in SATURATION_RULES:
            raise ValueError(f"defer_unseen must be one of {', '.join(SATURATION_RULES)}, got {defer_unseen!r}")
        # the rule for fingers seen since the last cut (defer_saturated) and for those never seen (defer_unseen)
        self.defer_saturated, self.defer_unseen = defer_saturated, defer_unseen
        self.model: PostureModel | None = None
        self._trees: TreeSet | None = None
        self._live = False  # prebuild() was called: trees are built in the background from then on
        self._loader: threading.Thread | None = None
        self._prebuilder: threading.Thread | None = None  # prebuild()'s thread
        self._stop = threading.Event()  # close(): ends a load / build / tree prebuild at its next check
        # set once the trees of PREFETCH (those the budget holds) are built, by prebuild()'s thread or, when the
        # model was still loading, by the loader thread before the model is published
        self.trees_ready = threading.Event()
        _LIVE.add(self)
        hi = self.limits.hi
        self._full = [float(hi[r, DIP] + hi[r, PIP] + hi[r, MP_FLEX]) for r in range(1, 5)]  # flexion 100 %
        self._columns: dict[tuple[int, ...], npt.NDArray[np.intp]] = {}
        self._hidden: list[Arr] | None = None
        self._ridge_eye: dict[int, Arr] = {}
        self._tf: Arr | None = None  # (N,) four-finger total flexion (pt) of each model posture
        self._sat_for: tuple[object, float | None] | None = None  # (tables, saturation(tables)), by identity
        self._knn = CoherentKnn(self.k)
        if model is not None:
            self._use(model)

    def _use(self, model: PostureModel, *, prebuild: bool = False) -> None:
        """Publish ``model`` (its query columns; with ``prebuild``, or once live, trees are built in the background)."""
        a, f = model.angles_deg, model.features
        base = np.column_stack([np.log(f[:, 0]) / TOL["log_area"], np.log(f[:, 1]) / TOL["log_perimeter"],
                                f[:, 2] / TOL["aspect"], f[:, 3] / TOL["roll_deg"], f[:, 4] / TOL["pitch_deg"]])
        flex = finger_flexion_pct(a, self.prof) / TOL["finger_flex_pct"]  # (N, 4)
        abd = a[:, 1:, MP_ABD] / TOL["finger_abd_deg"]
        per = [np.column_stack([a[:, 0, [CM_PALMAR, T_MP, T_IP]].sum(axis=1) / TOL["thumb_total_deg"],
                                a[:, 0, CM_RADIAL] / TOL["thumb_radial_deg"]])]
        per += [np.column_stack([flex[:, j], abd[:, j]]) for j in range(4)]
        # the fingers not seen: how likely each posture would hide their tips (the query says 1 for a
        # hidden tip, 0 for a seen but unsolved one), so an extended finger is not the answer for a hidden one
        hid: list[Arr] | None = None
        if model.hidden_p is not None:
            share = flexion_share_pct(a, self.prof)  # (N, 5)
            cap = HIDDEN_SATURATION
            hid = [np.minimum(np.interp(share[:, r], HIDDEN_GRID_PCT, model.hidden_p[r]), cap)[:, None]
                   / TOL["hidden_p"] for r in range(5)]
        # one set of trees per model and process (the query space depends only on the model)
        trees = trees_for(model)
        self._base, self._per_finger, self._hidden, self._trees = base, per, hid, trees
        self._store = _store(base, per, hid)  # its matrix is made when a live stream starts (or first needed)
        if prebuild or self._live:
            self._go_live(trees)
        self._tf = np.asarray(total_flexion_pt(a, self.prof), dtype=float)
        self.model = model  # last: a background build publishes the model only when all is ready

    def _load_in_background(self) -> None:
        """First use without a model: load / build it on a daemon thread; the fallback answers meanwhile."""
        if self._loader is not None or self._stop.is_set():
            return
        assert self.camera is not None
        self._live = True  # a stream is waiting: no frame builds a tree on its own thread

        def work() -> None:
            try:
                self._use(posture_model_for(self.prof, self.camera, stop=self._stop),  # type: ignore[arg-type]
                          prebuild=True)
            except BuildCancelled:
                log.info("posture model load stopped (its pipeline closed; nothing cached)")
            except Exception:  # noqa: BLE001 - the strategy keeps answering with its fallback
                log.exception("building the posture model failed; hidden fingers use the fallback")

        self._loader = threading.Thread(target=work, name="glovedrv-posture-model", daemon=True)
        self._loader.start()

    def warm_up(self) -> None:
        """Load (or, the first time for a hand, build) the model now, on the caller's thread.

        Batch tools (``glovedrv estimate``) call this before the first frame, so their output does not
        depend on how far a background load got; the daemon leaves it to the background instead.
        k-d trees are still built when first needed. :meth:`close` (from another thread) ends it early.
        """
        if self.model is None and self.camera is not None:
            try:
                self._use(posture_model_for(self.prof, self.camera, stop=self._stop))
            except BuildCancelled:
                log.info("posture model load stopped (its pipeline closed; nothing cached)")

    def close(self, timeout_s: float = 0.0) -> None:
        """Stop a load, build or tree prebuild in progress (at its next check: well under a second) and let the
        model go; ``timeout_s`` > 0 also waits that long for the loader thread to end."""
        self._stop.set()
        t = self._loader
        if t is not None and timeout_s > 0:
            t.join(timeout_s)

    def prebuild(self) -> None:
        """Get ready for a live stream (the daemon's warm-up, before it opens its source): the trees of
        :data:`PREFETCH` are built now on a background thread, while the source opens (about 0.05 s each and the
        import of ``scipy.spatial`` on a quiet machine; :attr:`trees_ready` is set when done); returns at once.
        From now on a k-d tree a frame needs is built on a background thread, exact brute force answering
        meanwhile (:mod:`glovedrv.temporal.posture_trees`). Without a model yet (it is loading in the background),
        the loader builds the trees before it publishes the model. The brute force's columns (12 MB, about 5 ms)
        are made here, before the stream: its memory is there from the first frame on."""
        self._live = True
        trees = self._trees
        if self.model is not None and trees is not None:
            try:
                self._store.ready()
            except Exception:  # noqa: BLE001 - a brute force makes them when first needed
                log.exception("making the posture prior's brute-force columns failed")
            t = threading.Thread(target=self._go_live, args=(trees,), name="glovedrv-posture-trees", daemon=True)
            self._prebuilder = t
            t.start()

    def _go_live(self, trees: TreeSet) -> None:
        """Build the trees of :data:`PREFETCH` that fit the budget, on the caller's thread; then :attr:`trees_ready`."""
        self._live = True
        try:
            if not self._stop.is_set():
                self._store.ready()  # (made by prebuild() unless the model was loading): no copy at a set's first ask
                got = trees.prebuild(PREFETCH, self._columns_for, self._stop)
                log.debug("posture k-d trees built for a live stream: %s", got)
        except Exception:  # noqa: BLE001 - a frame that needs a missing tree builds it later, brute force meanwhile
            log.exception("building the first posture k-d trees failed; they are built when a frame needs them")
        finally:
            self.trees_ready.set()

    def wait_trees(self, timeout_s: float | None = None) -> bool:
        """Block until the trees of :meth:`prebuild` and those a frame queued are built; False on timeout. (While the
        model still loads in the background, its loader builds them: this does not wait for that.)"""
        end = None if timeout_s is None else time.monotonic() + timeout_s
        t = self._prebuilder
        if t is not None:
            t.join(timeout_s)
            if t.is_alive():
                return False
        left = None if end is None else max(0.0, end - time.monotonic())
        return self._trees.wait_idle(left) if self._trees is not None else True

    def _columns_for(self, answered: tuple[int, ...]) -> ColumnBlocks:
        return _columns(self._base, self._per_finger, self._hidden, answered, self._store)

    def reset(self) -> None:
        self._knn.reset()
        if self.fallback is not None and not isinstance(self.fallback, str):  # a registered one: its owner resets it
            self.fallback.reset()

    def _fallback(self, ctx: EstimationContext) -> OcclusionStrategy | None:
        """The strategy this one leans on: ``fallback`` itself, or the pipeline's strategy of that name."""
        fb = self.fallback
        return ctx.strategies.get(fb) if isinstance(fb, str) else fb

    def after_frame(self, history: object = None) -> None:
        """Between frames (the daemon: after the datagrams went out): cut the k-NN block around this frame's
        query, so a next query near it skips the tree walk (:class:`~glovedrv.temporal.knn_cache.CoherentKnn`;
        the same answers either way)."""
        if self.model is not None:
            self._knn.prepare()

    def saturation(self, tables: object) -> float | None:
        """The saturation point (four-finger total flexion, pt) as ``tables`` define it, or None.

        From the table set's generation settings (``generated.settings`` in its metadata): the four fingers at
        ``saturation_pip_deg`` on this profile's synergies
        (:func:`~glovedrv.estimation.tablegen.saturation_flexion_pt`).
        None -- never defer -- when there are no tables, or they were built without the fist prior of saturated
        cells (``fist_prior_frac`` 0 or absent, or no fist-prior pose valid): their saturated cells hold no
        clenched prior.
        """
        if tables is None:
            return None
        if self._sat_for is not None and self._sat_for[0] is tables:
            return self._sat_for[1]
        out: float | None = None
        gen = getattr(getattr(tables, "meta", None), "generated", None)
        st = gen.get("settings") if isinstance(gen, dict) else None
        if isinstance(st, dict) and float(st.get("fist_prior_frac") or 0.0) > 0 \
                and int(gen.get("fist_prior_poses") or 0) > 0 and "saturation_pip_deg" in st:
            from glovedrv.estimation.tablegen import GenerationSettings, saturation_flexion_pt

            gs = GenerationSettings(saturation_pip_deg=float(st["saturation_pip_deg"]))
            out = saturation_flexion_pt(self.prof, gs)
        self._sat_for = (tables, out)  # holding it: an id() could be reused
        return out

    def _tree(self, answered: tuple[int, ...]):  # type: ignore[no-untyped-def]
        assert self._trees is not None
        return self._trees.get(answered, lambda: self._columns_for(answered), self._live)

    def query_vector(self, ctx: EstimationContext, answered: tuple[int, ...]) -> Arr | None:
        """The frame's query in tolerance units: (log A, log P, aspect, roll, pitch), then per answered
        finger its flexion (thumb: total angle) and abduction (thumb: CM radial). Plain floats: with
        five fingers, per-element numpy calls would cost more than the arithmetic."""
        sil, m = ctx.features.silhouette, ctx.features.marker
        if sil is None or m is None:
            return None
        area, perim, aspect = float(sil.area_mm2), float(sil.perimeter_mm), float(sil.aspect)
        if not (area > 0 and perim > 0 and math.isfinite(aspect)):
            return None
        w = ctx.wrist
        if w is not None:  # the estimator's marker_wrist: the same angles as rotation_to_rpy_deg(m.rotation)
            roll, pitch = w.rotation_deg[0], w.rotation_deg[1]
        else:
            from glovedrv.geometry import rotation_to_rpy_deg

            roll, pitch, _ = rotation_to_rpy_deg(np.asarray(m.rotation))
        q = [math.log(area) / TOL["log_area"], math.log(perim) / TOL["log_perimeter"], aspect / TOL["aspect"],
             roll / TOL["roll_deg"], pitch / TOL["pitch_deg"]]
        for r in answered:
            a = ctx.answers[r].angles_deg
            if r == 0:
                q += [(float(a[CM_PALMAR]) + float(a[T_MP]) + float(a[T_IP])) / TOL["thumb_total_deg"],
                      float(a[CM_RADIAL]) / TOL["thumb_radial_deg"]]
            else:  # synergy.finger_flexion_pct, one finger
                flex = (float(a[DIP]) + float(a[PIP]) + float(a[MP_FLEX])) / self._full[r - 1] * 100.0
                q += [flex / TOL["finger_flex_pct"], float(a[MP_ABD]) / TOL["finger_abd_deg"]]
        if self._hidden is not None:
            vis, one = ctx.features.tip_visible, HIDDEN_SATURATION / TOL["hidden_p"]
            q += [0.0 if vis[r] else one for r in range(5) if r not in answered]
        return np.array(q)

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        answers = ctx.answers
        hidden = [r for r in fingers if r not in answers]
        if not hidden:
            return {}
        vis = ctx.features.tip_visible
        answered = tuple(r for r in sorted(answers) if vis[r])  # condition on what was seen, not guessed
        q = self.query_vector(ctx, answered)
        if q is None:
            return {}
        model = self.model
        if model is None:  # loaded / built when first needed, off the frame thread
            self._load_in_background()
            fallback = self._fallback(ctx)
            return fallback.estimate(ctx, hidden) if fallback is not None else {}
        # exact k-NN; near the last frame's query it is answered from a block cut between frames (after_frame)
        tree = self._tree(answered)
        dist, idx = self._knn.query(tree, answered, q)
        k = len(idx)
        mid = (k - 1) // 2  # k-d tree distances come sorted: their median is the middle one (or two)
        h = max(float(dist[mid]) if k % 2 else 0.5 * (float(dist[mid]) + float(dist[mid + 1])), 1e-6)
        w = np.exp(-0.5 * (dist / h) ** 2)
        w /= w.sum()
        # where the library is sparse around the query, lean on the fallback (the table's equal split)
        nearest = float(dist[0])
        w_post = math.exp(-0.5 * (nearest / self.dense_distance) ** 2)
        fallback = self._fallback(ctx)
        fb = fallback.estimate(ctx, hidden) if fallback is not None else {}
        out: dict[int, FingerAnswer] = {}
        rules = (self.defer_saturated, self.defer_unseen)
        sat = self.saturation(ctx.tables) if fb and rules != ("off", "off") else None
        if sat is not None:
            # the silhouette is past the point where it tells flexion apart: the table's fist prior answers
            unseen = ctx.never_seen
            for r in self._deferred(sat, fb, idx, w, [r for r in hidden if r > 0 and r in fb], unseen):
                got = fb[r]
                out[r] = fast_replace(got, extra={**got.extra, "posture": "saturated", "nearest": nearest,
                                                  "prior_weight": 0.0, "never_seen": r in unseen})
            hidden = [r for r in hidden if r not in out]
        if not hidden:
            return out
        # only the hidden fingers' columns of the (k, 20) neighbour angles: every step below is per column
        cols = self._columns.get(key := tuple(hidden))
        if cols is None:
            cols = self._columns[key] = np.concatenate([np.arange(4 * r, 4 * r + 4) for r in hidden])
        nb = model.angle_rows(idx, cols)  # (k, C), C = 4 * len(hidden)
        data = tree.data
        # the P(hidden) columns (last) only select neighbours: the query sits at their cap, so a regression
        # on them would extrapolate every hidden finger toward a fist
        d = 5 + 2 * len(answered)
        # one weighted covariance of [query features | neighbour angles] serves the spread (its angle
        # diagonal) and the local linear fit (its feature block and feature-angle block)
        m = np.concatenate((data[idx, :d], nb), axis=1) if self.local_linear else nb
        m_mean = w @ m
        mc = m - m_mean
        cov = (mc.T * w) @ mc if self.local_linear else None
        var = cov.diagonal()[d:] if cov is not None else w @ (mc * mc)
        spread = np.sqrt(var).reshape(-1, 4).mean(axis=1)  # (len(hidden),) deg: the neighbours' weighted std
        if self.aggregate == "median":  # weighted median: robust, and keeps the mass the joint limits pile up
            est = _weighted_median(nb, w)
        else:
            est = m_mean[-nb.shape[1]:]
        if cov is not None:  # weighted ridge regression on the neighbours removes the first-order bias
            eye = self._ridge_eye.get(d)
            if eye is None:
                eye = self._ridge_eye[d] = self.ridge * np.eye(d)
            # sum_j w_j xc_j = 0, so the regression of (angles - est) on the centred features is that of
            # the centred angles: the feature-angle block of cov
            beta = np.linalg.solve(cov[:d, :d] + eye, cov[:d, d:])  # (D, C)
            est = est - (m_mean[:d] - q[:d]) @ beta  # evaluated at the query: features - mean = q - mean
        full = np.zeros((5, 4))
        full[hidden] = est.reshape(-1, 4)
        full = self.limits.clamp(full)
        for j, r in enumerate(hidden):
            sp = float(spread[j])
            conf = min(max(w_post * math.exp(-sp / 15.0), 0.05), 0.9)
            a = full[r]
            got = fb.get(r)
            if got is not None:
                a = w_post * a + (1.0 - w_post) * np.asarray(got.angles_deg, dtype=float)
                conf = w_post * conf + (1.0 - w_post) * float(got.confidence)
            out[r] = FingerAnswer(a, self.name, conf, {"nearest": nearest, "prior_weight": w_post, "spread_deg": sp})
        return out

    def _deferred(self, pt: float, fb: dict[int, FingerAnswer], idx: npt.NDArray[np.intp], w: Arr,
                  rows: list[int], unseen: Sequence[int] | frozenset[int]) -> list[int]:
        """The ``rows`` (hidden long fingers the table answered) that take the table's answer: its total flexion is
        past the saturation point ``pt`` and, under rule ``both``, so is the prior's own answer. Fingers seen since
        the last cut follow ``defer_saturated`` (the table reads hands at PIP 60-80 past the point), fingers in
        ``unseen`` (no sighting since the start / last cut) ``defer_unseen`` (docs/temporal.md, "No history")."""
        if not rows or self._tf is None:
            return []
        tf = next((got.total_flexion_pt for got in fb.values()), None)
        if tf is None or not float(tf) >= pt:
            return []
        rule = {r: self.defer_unseen if r in unseen else self.defer_saturated for r in rows}
        if "both" in rule.values() and not self._prior_saturated(pt, idx, w):
            return [r for r in rows if rule[r] == "table"]
        return [r for r in rows if rule[r] != "off"]

    def _prior_saturated(self, pt: float, idx: npt.NDArray[np.intp], w: Arr) -> bool:
        """The prior's answer -- the neighbours' weighted median of four-finger flexion -- is past ``pt``."""
        assert self._tf is not None
        return bool(_weighted_median(self._tf[idx][:, None], w)[0] >= pt)


_LIVE: weakref.WeakSet[PostureStrategy] = weakref.WeakSet()  # strategies that may have a load in progress
SHUTDOWN_WAIT_S = 2.0  # at interpreter exit, how long all loads together get to reach a check


@atexit.register
def _stop_loads_at_exit() -> None:
    """At interpreter exit: stop every load and tree build in progress, never mid-render (a daemon thread inside OpenCV
    while the interpreter finalises can crash it); at most :data:`SHUTDOWN_WAIT_S` in all."""
    live = list(_LIVE)
    for strat in live:
        strat._stop.set()
    from glovedrv.temporal.posture_model import _TREES, wait_builds

    trees = list(_TREES.values())
    for ts in trees:
        ts.stop()
    from glovedrv.exiting import exiting_without_teardown

    if exiting_without_teardown():  # os._exit follows: no finalisation for a running load to crash in
        return
    end = time.monotonic() + SHUTDOWN_WAIT_S
    for strat in live:
        for t in (strat._loader, strat._prebuilder):
            if t is not None:
                t.join(max(0.0, end - time.monotonic()))
    for ts in trees:
        ts.join(max(0.0, end - time.monotonic()))
    wait_builds(max(0.0, end - time.monotonic()))  # a build on another thread (the daemon's warm-up) stops too


def make_posture_strategy(ctx: Any) -> PostureStrategy:
    """StrategyFactory of ``posture``: the model comes from the ``posture_model`` setting, else from the cache
    (built in the background on first use; the registered ``table`` strategy, found in the frame's
    ``ctx.strategies``, answers meanwhile and where the prior is sparse)."""
    return PostureStrategy(ctx.hand, ctx.settings.posture_model, camera=ctx.camera, fallback="table")


@hookimpl
def glovedrv_register_occlusion_strategies(register: Register) -> None:
    """Built-in plugin: the posture prior, ``posture``."""
    register("posture", make_posture_strategy)
