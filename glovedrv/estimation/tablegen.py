"""Generating a table set from the hand model by rendering (the thesis's future work, §11).

Poses are sampled along the grasp synergies (:func:`sample_poses`): a common
four-finger PIP flexion with per-finger variation (or, for a share of the poses,
independent per-finger flexion, so poses like "scissors" are covered), small MP
abduction, a small scatter of DIP and MP about their synergies, the thumb's CM
palmar angle uniform over its range (MP, IP, CM radial follow eq. 4.6, 2.3, 4.8, so
T covers 0..230 deg), and a spread of wrist tilts, in-image rotations, distances
and offsets. Optionally a share of the poses (``limit_fist_frac``, ``limit_flat_frac``; off
by default) *dwells at the ends of the range*: the four fingers clenched a few degrees short of
their flexion limits (DIP 0.85-1.25 x its synergy), or flat near 0. The sampling distribution is
the tables' prior (a cell holds the median of its samples), and real hands rest at those ends far
more than a uniform draw says (a fist is at the flexion limits, an open hand at 0; power grasps are
the most used grasps in daily tasks, Bullock et al., IEEE Trans. Haptics 2013); at the fist end the
silhouette stops changing, so the prior decides. With the a-priori shares 10 % / 5 % the fist got
better on both benches but scissors and half-bent hands worse, net neutral on the held-out bench
(docs/estimation.md), so the shipped tables are built without it.

What the shipped tables do use is that prior *confined to where the silhouette carries no
information* (``fist_prior_frac``, on by default): a share of poses with the four fingers clenched
a few degrees short of their limits, DIP on its synergy, is rendered in addition to the grasp
prior and enters only the ``total_flexion`` cells that are saturated -- cells whose grasp-prior
samples lie (their lower quartile) past the flexion at which the dorsal silhouette stops changing
(PIP ``saturation_pip_deg`` = 80 on the synergies). There the cell holds the median of both
together; every other cell, the tables' axes and the ``thumb_total`` tables are exactly what the
grasp prior alone gives (so half-bent hands, scissors and the thumb are untouched).
Each pose is rendered as a silhouette
(``SyntheticCamera.render_silhouettes``) and measured with the front end's own
``silhouette_features``; the samples are binned (:func:`bin_tables`) into

- ``total_flexion``: per thumb total angle key (0, 10, .., 230 deg), (A, P) -> TF;
- ``thumb_total``: per aspect key (step 0.1 over the aspect range seen), (A, P) -> T.

A sample goes to the two keys bracketing its T (or aspect) with linear weights
(the same weights eq. 3.4 uses to read them back); each key's table spans the
central 99 % of its samples' A and P; a cell holds the weighted mean, empty cells
take the mean of their neighbours (§7). Work is split into fixed chunks, each
with its own seed, so the result does not depend on the number of workers.
"""

from __future__ import annotations

import itertools
import logging
import math
import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from glovedrv import __version__
from glovedrv.estimation.tables import TableSet, TableStack, build_meta, fill_empty, make_stack
from glovedrv.geometry import hand_rotation
from glovedrv.joints import DIP, MP_FLEX, PIP
from glovedrv.limits import clamp
from glovedrv.pose import WristPose
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.synergy import dip_ratios, fill_synergies, grasp_pose, thumb_total_deg, total_flexion_pt

log = logging.getLogger(__name__)

Arr = npt.NDArray[np.float64]
HAND_CENTRE_PER_LENGTH = 0.27  # hand-frame y of the middle of the open hand (marker..fingertips) / hand length
MIN_TABLE_SAMPLES = 8  # a table with fewer samples copies its nearest neighbour in key space
CHUNK = 1000  # poses per work unit (each seeded from (seed, chunk index))
SAMPLE_COLUMNS = ("area_mm2", "perimeter_mm", "aspect", "thumb_total_deg", "total_flexion_pt", "roll_deg",
                  "pitch_deg", "yaw_deg", "distance_mm", "prior")
PRIOR_COLUMN = SAMPLE_COLUMNS.index("prior")  # 0: a pose of the grasp prior; 1: a fist-prior pose (see fist_prior_frac)
FIST_INWARD_SD_DEG = 4.0  # fist-prior poses: PIP and MP a half-normal "few degrees" short of their limits
FIST_STREAM = 1  # fist-prior chunks draw from the seed sequence (seed, chunk, FIST_STREAM), apart from the base chunks


@dataclass(frozen=True)
class GenerationSettings:
    """How a table set is generated (stored in tables.yaml ``generated``)."""

    poses: int = 200_000
    seed: int = 0
    size: tuple[int, int] = (320, 240)  # render size; features are metric, so resolution barely matters
    tilt_deg: float = 30.0  # roll and pitch uniform in +-this
    yaw_deg: float = 30.0
    distance_mm: tuple[float, float] = (250.0, 500.0)
    offset_frac: float = 0.05  # x, y offset of the hand's centre from the optical axis, uniform in +-this x distance
    independent_frac: float = 0.1  # share of poses with independent per-finger PIP (not a grasp)
    finger_spread_deg: float = 12.0  # sd of per-finger PIP about the common flexion
    abd_sd_deg: float = 5.0
    synergy_sd_deg: float = 5.0  # sd of DIP and MP about their synergies (real hands deviate)
    # dwelling at the ends of the range (module docstring): shares of all poses whose four fingers are
    # clenched a few degrees short of their flexion limits / flat near 0. Off by default: measured mixed
    # (docs/estimation.md, "Limit dwelling"); 0.10 / 0.05 is the a-priori setting that was measured
    limit_fist_frac: float = 0.0
    limit_flat_frac: float = 0.0
    # the fist prior of the total-flexion tables' saturated cells (module docstring): this share of ``poses`` is
    # rendered *in addition*, the four fingers clenched at their limits (DIP on its synergy); these poses enter only
    # the total_flexion cells whose grasp-prior samples lie (lower quartile) past ``saturation_pip_deg`` (the four
    # fingers at that PIP on the synergies), where the silhouette no longer tells the flexion apart. 0: off.
    # The share is the a-priori 10 % of the limit-dwelling experiment (docs/estimation.md).
    fist_prior_frac: float = 0.10
    saturation_pip_deg: float = 80.0  # docs/estimation.md "Limits": past about PIP 80 the silhouette stops changing
    saturation_quantile: float = 0.25  # saturated cell: its grasp-prior samples' lower quartile is past that point
    thumb_keys_deg: tuple[float, ...] = tuple(float(t) for t in range(0, 231, 10))
    aspect_step: float = 0.1
    tilt_keys_deg: tuple[float, ...] = (-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0)  # pitch keys; () = none
    roll_keys_deg: tuple[float, ...] = (-30.0, 0.0, 30.0)  # roll keys (roll matters less than pitch); () = none
    area_cells: int = 24
    perimeter_cells: int = 24
    coverage: tuple[float, float] = (0.5, 99.5)  # percentiles of A and P each table spans
    cell_statistic: str = "median"  # per cell: weighted "median" (minimises the mean absolute error) or "mean"

    @property
    def fist_poses(self) -> int:
        """Number of fist-prior poses rendered in addition to ``poses``."""
        return int(round(self.poses * max(self.fist_prior_frac, 0.0)))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["thumb_keys_deg"] = list(self.thumb_keys_deg)
        d["tilt_keys_deg"] = list(self.tilt_keys_deg)
        d["roll_keys_deg"] = list(self.roll_keys_deg)
        return d


def sample_poses(prof: HandProfile, n: int, rng: np.random.Generator, s: GenerationSettings,
                 ) -> tuple[Arr, list[WristPose]]:
    """``n`` poses (n, 5, 4) on (and scattered about) the grasp synergies, and their wrists."""
    common = rng.uniform(0.0, 100.0, n)
    pip = np.clip(common[:, None] + rng.normal(0.0, s.finger_spread_deg, (n, 4)), 0.0, 100.0)
    indep = rng.random(n) < s.independent_frac
    pip[indep] = rng.uniform(0.0, 100.0, (int(indep.sum()), 4))
    lo_cm, hi_cm = prof.limits_deg.thumb.cm_palmar
    cm = rng.uniform(lo_cm, hi_cm, n)
    a = grasp_pose(prof, pip, cm, abd=rng.normal(0.0, s.abd_sd_deg, (n, 4)))
    a[:, 1:, DIP] += rng.normal(0.0, s.synergy_sd_deg, (n, 4))
    a[:, 1:, MP_FLEX] += rng.normal(0.0, s.synergy_sd_deg, (n, 4))
    a = fill_synergies(a, prof)
    if s.limit_fist_frac > 0 or s.limit_flat_frac > 0:
        _dwell_at_limits(prof, a, rng, s)
    a = clamp(a, prof)
    rot = np.column_stack([rng.uniform(-s.tilt_deg, s.tilt_deg, n), rng.uniform(-s.tilt_deg, s.tilt_deg, n),
                           rng.uniform(-s.yaw_deg, s.yaw_deg, n)])
    dist = rng.uniform(s.distance_mm[0], s.distance_mm[1], n)
    off = rng.uniform(-s.offset_frac, s.offset_frac, (n, 2)) * dist[:, None]
    centre = np.array([0.0, HAND_CENTRE_PER_LENGTH * prof.anthropometry.hand_length_mm, 0.0])
    wrists = []
    for i in range(n):  # aim the camera at the middle of the hand (marker to fingertips), then offset
        c = hand_rotation(rot[i]) @ centre
        wrists.append(WristPose((float(off[i, 0] - c[0]), float(off[i, 1] - c[1]), float(dist[i])),
                                (float(rot[i, 0]), float(rot[i, 1]), float(rot[i, 2]))))
    return a, wrists


def _dwell_at_limits(prof: HandProfile, a: Arr, rng: np.random.Generator, s: GenerationSettings) -> None:
    """In place: a share of the poses clenched at the four fingers' flexion limits, a share flat (docstring)."""
    n = a.shape[0]
    u = rng.random(n)
    fist = u < s.limit_fist_frac
    flat = (u >= s.limit_fist_frac) & (u < s.limit_fist_frac + s.limit_flat_frac)
    inward = np.abs(rng.normal(0.0, 4.0, (n, 4, 2)))  # a few degrees short of the limit
    k_dip = rng.uniform(0.85, 1.25, (n, 4))  # a tight fist presses the DIP past the 2/3 synergy
    lim = prof.limits_deg
    kd = dip_ratios(prof)  # per-finger DIP / PIP (the profile's coupling, else the synergy)
    for j, name in enumerate(("index", "middle", "ring", "little")):
        g = getattr(lim, name)
        pip_f, mp_f = g.pip[1] - inward[:, j, 0], g.mp_flex[1] - inward[:, j, 1]
        a[fist, j + 1, PIP] = pip_f[fist]
        a[fist, j + 1, MP_FLEX] = mp_f[fist]
        a[fist, j + 1, DIP] = np.minimum(kd[j] * pip_f * k_dip[:, j], g.dip[1])[fist]
        a[flat, j + 1, PIP] = inward[flat, j, 0]
        a[flat, j + 1, MP_FLEX] = inward[flat, j, 1]
        a[flat, j + 1, DIP] = kd[j] * inward[flat, j, 0]


def sample_fist_poses(prof: HandProfile, n: int, rng: np.random.Generator, s: GenerationSettings,
                      ) -> tuple[Arr, list[WristPose]]:
    """``n`` fist-prior poses: :func:`sample_poses` (thumb, abduction, wrist as the grasp prior) with the four
    fingers clenched a few degrees short of their PIP and MP flexion limits, DIP on its synergy (eq. 2.2) with
    the usual scatter (``synergy_sd_deg``)."""
    a, wrists = sample_poses(prof, n, rng, s)
    inward = np.abs(rng.normal(0.0, FIST_INWARD_SD_DEG, (n, 4, 2)))
    scatter = rng.normal(0.0, s.synergy_sd_deg, (n, 4))
    lim = prof.limits_deg
    kd = dip_ratios(prof)
    for j, name in enumerate(("index", "middle", "ring", "little")):
        g = getattr(lim, name)
        a[:, j + 1, PIP] = g.pip[1] - inward[:, j, 0]
        a[:, j + 1, MP_FLEX] = g.mp_flex[1] - inward[:, j, 1]
        a[:, j + 1, DIP] = kd[j] * a[:, j + 1, PIP] + scatter[:, j]
    return clamp(a, prof), wrists


def saturation_flexion_pt(prof: HandProfile, s: GenerationSettings) -> float:
    """TF (pt) of the four fingers at ``s.saturation_pip_deg`` on the synergies: cells answering more are saturated."""
    a = grasp_pose(prof, np.full(4, float(s.saturation_pip_deg)), 0.0)
    return float(np.asarray(total_flexion_pt(a[None], prof)).reshape(-1)[0])


# ---------------------------------------------------------------- rendering (worker side)

_WORKER: dict[str, Any] = {}


def _init_worker(prof_data: dict[str, Any], cam_data: dict[str, Any], settings: GenerationSettings) -> None:
    from glovedrv.render import RenderOptions, SyntheticCamera

    prof = HandProfile.model_validate(prof_data)
    cam = CameraProfile.model_validate(cam_data)
    sc = SyntheticCamera(prof, cam, RenderOptions(markers=True))
    _WORKER.update(prof=prof, cam=sc, settings=settings, lens=sc.lens_for(settings.size))


def _init_pool_worker(prof_data: dict[str, Any], cam_data: dict[str, Any], settings: GenerationSettings) -> None:
    """A pool worker ignores SIGINT: a Ctrl-C in the terminal reaches the whole process group, and the
    parent alone stops (the pool is terminated as it unwinds), so no worker prints a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _init_worker(prof_data, cam_data, settings)


def _render_chunk(chunk: int) -> tuple[int, Arr]:
    from glovedrv.features.silhouette import silhouette_features

    prof: HandProfile = _WORKER["prof"]
    s: GenerationSettings = _WORKER["settings"]
    sc = _WORKER["cam"]
    lens = _WORKER["lens"]
    n_base = (s.poses + CHUNK - 1) // CHUNK
    if chunk < n_base:
        n = min(CHUNK, s.poses - chunk * CHUNK)
        a, wrists = sample_poses(prof, n, np.random.default_rng([s.seed, chunk]), s)
    else:  # a fist-prior chunk
        fc = chunk - n_base
        n = min(CHUNK, s.fist_poses - fc * CHUNK)
        a, wrists = sample_fist_poses(prof, n, np.random.default_rng([s.seed, fc, FIST_STREAM]), s)
    masks = sc.render_silhouettes(a, wrists, s.size)
    a_r = sc.rendered_angles(a)
    centre = np.asarray(prof.markers.aruco.center_mm, dtype=float)
    out = np.full((n, len(SAMPLE_COLUMNS)), np.nan)
    out[:, 3] = thumb_total_deg(a_r)
    out[:, 4] = total_flexion_pt(a_r, prof)
    out[:, PRIOR_COLUMN] = 0.0 if chunk < n_base else 1.0
    for i in range(n):
        w = wrists[i]
        m = masks[i]
        if m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any():
            continue  # cut by the image border: its area and hull are not the hand's (dropped)
        f = silhouette_features(m, w.rotation_matrix(), w.position_mm, centre, lens.fx, lens.fy,
                                lens.cx, lens.cy)
        out[i, 0:3] = (f.area_mm2, f.perimeter_mm, f.aspect)
        out[i, 5:8] = w.rotation_deg
        out[i, 8] = w.position_mm[2]
    return chunk, out


def render_samples(prof: HandProfile, cam: CameraProfile, s: GenerationSettings, workers: int | None = None,
                   progress: Callable[[int], None] | None = None) -> Arr:
    """Render and measure ``s.poses`` poses, then ``s.fist_poses`` fist-prior poses; (poses + fist_poses,
    len(SAMPLE_COLUMNS)) in :data:`SAMPLE_COLUMNS` order, pose order. ``progress`` is told the work done in
    units of ``s.poses`` (so a bar over ``s.poses`` ends full)."""
    n_chunks = (s.poses + CHUNK - 1) // CHUNK + (s.fist_poses + CHUNK - 1) // CHUNK
    scale = s.poses / max(s.poses + s.fist_poses, 1)
    done = [0, 0]  # poses rendered, poses reported

    def report(k: int) -> None:
        done[0] += k
        step = round(done[0] * scale) - done[1]
        done[1] += step
        if progress and step:
            progress(step)

    workers = max(1, min(workers or os.cpu_count() or 1, n_chunks))
    args = (prof.model_dump(mode="json"), cam.model_dump(mode="json"), s)
    parts: dict[int, Arr] = {}
    if workers == 1:
        _init_worker(*args)
        for c in range(n_chunks):
            k, arr = _render_chunk(c)
            parts[k] = arr
            report(len(arr))
    else:
        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
        with ctx.Pool(workers, initializer=_init_pool_worker, initargs=args) as pool:
            for k, arr in pool.imap_unordered(_render_chunk, range(n_chunks)):
                parts[k] = arr
                report(len(arr))
    return np.concatenate([parts[c] for c in range(n_chunks)])


# ---------------------------------------------------------------- binning

def _key_weights(x: Arr, keys: Arr) -> tuple[npt.NDArray[np.intp], Arr]:
    """Lower bracketing key index and the upper key's weight (eq. 3.4's weights) for each x."""
    if len(keys) == 1:
        return np.zeros(len(x), np.intp), np.zeros(len(x))
    xc = np.clip(x, keys[0], keys[-1])
    j = np.clip(np.searchsorted(keys, xc, side="right") - 1, 0, len(keys) - 2)
    return j, (xc - keys[j]) / (keys[j + 1] - keys[j])


def _spread(key_values: Sequence[Arr], key_grid: Sequence[Arr], n: int,
            ) -> tuple[npt.NDArray[np.intp], Arr, npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Spread n samples over the 2^d surrounding points of the key grid with multilinear weights.

    Returns (table, weight, sample index) sorted by table, and the bounds of each table's run."""
    shape = tuple(len(g) for g in key_grid)
    strides = [int(np.prod(shape[i + 1:])) for i in range(len(shape))]
    bw = [_key_weights(np.asarray(x, float), np.asarray(g, float)) for x, g in zip(key_values, key_grid, strict=True)]
    tab_l, w_l, idx_l = [], [], []
    for corner in itertools.product((0, 1), repeat=len(shape)):
        if any(b and shape[ax] == 1 for ax, b in enumerate(corner)):
            continue
        flat = np.zeros(n, np.intp)
        w = np.ones(n)
        for ax, b in enumerate(corner):
            j, wh = bw[ax]
            flat += (j + b) * strides[ax]
            w *= wh if b else 1.0 - wh
        keep = w > 1e-9
        tab_l.append(flat[keep])
        w_l.append(w[keep])
        idx_l.append(np.flatnonzero(keep))
    tab, wts, sidx = np.concatenate(tab_l), np.concatenate(w_l), np.concatenate(idx_l)
    order = np.argsort(tab, kind="stable")
    tab, wts, sidx = tab[order], wts[order], sidx[order]
    return tab, wts, sidx, np.searchsorted(tab, np.arange(int(np.prod(shape)) + 1))


def _cells(aa: Arr, pp: Arr, ax_a: Arr, ax_p: Arr) -> npt.NDArray[np.intp]:
    """Flat cell index (area-major) of each (A, P) sample on a table's axes (nearest centre, clipped)."""
    na, np_ = len(ax_a), len(ax_p)
    ia = np.clip(np.rint((aa - ax_a[0]) / (ax_a[-1] - ax_a[0]) * (na - 1)).astype(np.intp), 0, na - 1)
    ip = np.clip(np.rint((pp - ax_p[0]) / (ax_p[-1] - ax_p[0]) * (np_ - 1)).astype(np.intp), 0, np_ - 1)
    return ia * np_ + ip


def bin_tables(kind: str, area: Arr, perimeter: Arr, key_values: Sequence[Arr], key_axes: Sequence[str],
               key_grid: Sequence[Arr], value: Arr, s: GenerationSettings,
               extra: tuple[Arr, Arr, Sequence[Arr], Arr] | None = None, merge_above: float = math.inf,
               ) -> TableStack:
    """Bin samples into one table per point of the key grid (see the module docstring).

    ``key_values``: per key axis the samples' values (N,); ``key_grid``: per axis its keys.
    A sample is spread over the 2^d surrounding grid points with multilinear weights.
    ``extra`` (area, perimeter, key values, value) of prior samples (the fist prior): they do not
    move the tables' axes, and enter only the cells whose samples' ``s.saturation_quantile`` quantile
    is at least ``merge_above`` (saturated cells: nearly all of them past it), or that no other sample
    reached; there the cell holds the statistic of both together and counts both.
    """
    shape = tuple(len(g) for g in key_grid)
    n = len(area)
    tab, wts, sidx, bounds = _spread(key_values, key_grid, n)
    if extra is not None:
        ea, ep, ekv, ev = extra
        _, ewts, esidx, ebounds = _spread(ekv, key_grid, len(ea))
    n_t = int(np.prod(shape))
    na, np_ = s.area_cells, s.perimeter_cells
    ax_a, ax_p = np.empty((n_t, na)), np.empty((n_t, np_))
    vals, cnts = np.empty((n_t, na, np_)), np.empty((n_t, na, np_))
    empty = []
    for k in range(n_t):
        lo, hi = bounds[k], bounds[k + 1]
        if hi - lo < MIN_TABLE_SAMPLES:
            empty.append(k)
            continue
        sel, ww = sidx[lo:hi], wts[lo:hi]
        aa, pp, vv = area[sel], perimeter[sel], value[sel]
        a_lo, a_hi = np.percentile(aa, s.coverage)
        p_lo, p_hi = np.percentile(pp, s.coverage)
        a_hi = max(a_hi, a_lo + 1.0)
        p_hi = max(p_hi, p_lo + 1.0)
        ax_a[k], ax_p[k] = np.linspace(a_lo, a_hi, na), np.linspace(p_lo, p_hi, np_)
        ci = _cells(aa, pp, ax_a[k], ax_p[k])
        wsum = np.bincount(ci, ww, na * np_).reshape(na, np_)
        if s.cell_statistic == "median":
            cell = _weighted_medians(ci, vv, ww, na * np_).reshape(na, np_)
        else:
            vsum = np.bincount(ci, ww * vv, na * np_).reshape(na, np_)
            cell = np.divide(vsum, wsum, out=np.zeros_like(vsum), where=wsum > 0)
        if extra is not None and ebounds[k + 1] > ebounds[k]:
            cell, wsum = _merge_prior(cell, wsum, ci, vv, ww, ax_a[k], ax_p[k], ea, ep, ev,
                                      esidx[ebounds[k]:ebounds[k + 1]], ewts[ebounds[k]:ebounds[k + 1]],
                                      merge_above, s)
        vals[k] = fill_empty(cell, wsum)
        cnts[k] = wsum
    if len(empty) == n_t:
        raise ValueError(f"{kind}: no table has {MIN_TABLE_SAMPLES} samples (generate more poses)")
    if empty:  # a key combination no pose reached: copy the nearest table in key space, counts 0 (low confidence)
        full = np.array([k for k in range(n_t) if k not in set(empty)])
        pos = np.array(np.unravel_index(np.arange(n_t), shape)).T / np.maximum(np.array(shape) - 1, 1)
        for k in empty:
            src = full[np.argmin(np.linalg.norm(pos[full] - pos[k], axis=1))]
            ax_a[k], ax_p[k], vals[k], cnts[k] = ax_a[src], ax_p[src], vals[src], 0.0
        log.info("%s: %d of %d tables had under %d samples and copy their nearest neighbour",
                 kind, len(empty), n_t, MIN_TABLE_SAMPLES)
    return make_stack(kind, tuple(key_axes), tuple(np.asarray(g, float) for g in key_grid), ax_a, ax_p, vals, cnts)


def _merge_prior(cell: Arr, wsum: Arr, ci: npt.NDArray[np.intp], vv: Arr, ww: Arr, ax_a: Arr, ax_p: Arr,
                 ea: Arr, ep: Arr, ev: Arr, esel: npt.NDArray[np.intp], ew: Arr, merge_above: float,
                 s: GenerationSettings) -> tuple[Arr, Arr]:
    """One table's cells with the prior samples ``esel`` (weights ``ew``) merged where saturated (bin_tables)."""
    na, np_ = cell.shape
    eci = _cells(ea[esel], ep[esel], ax_a, ax_p)
    esum = np.bincount(eci, ew, na * np_).reshape(na, np_)
    low = _weighted_medians(ci, vv, ww, na * np_, s.saturation_quantile).reshape(na, np_)
    sat = (esum > 0) & ((wsum <= 0) | (low >= merge_above))
    if not sat.any():
        return cell, wsum
    ci2, vv2, ww2 = np.concatenate([ci, eci]), np.concatenate([vv, ev[esel]]), np.concatenate([ww, ew])
    if s.cell_statistic == "median":
        both = _weighted_medians(ci2, vv2, ww2, na * np_).reshape(na, np_)
    else:
        both = (np.bincount(ci2, ww2 * vv2, na * np_).reshape(na, np_) / np.maximum(wsum + esum, 1e-300))
    return np.where(sat, both, cell), np.where(sat, wsum + esum, wsum)


def _weighted_medians(cell: npt.NDArray[np.intp], v: Arr, w: Arr, n_cells: int, frac: float = 0.5) -> Arr:
    """Weighted median (``frac`` 0.5; another quantile for other ``frac``) of ``v`` per cell index (0 where a
    cell has no sample), vectorised."""
    order = np.lexsort((v, cell))
    c, vs, ws = cell[order], v[order], w[order]
    cw = np.cumsum(ws)
    starts = np.searchsorted(c, np.arange(n_cells), side="left")
    ends = np.searchsorted(c, np.arange(n_cells), side="right")
    out = np.zeros(n_cells)
    has = ends > starts
    base = np.where(starts > 0, cw[np.maximum(starts - 1, 0)], 0.0)
    half = base + frac * (cw[np.maximum(ends - 1, 0)] - base)
    idx = np.searchsorted(cw, half, side="left")
    out[has] = vs[np.clip(idx[has], starts[has], ends[has] - 1)]
    return out


def aspect_keys(aspect: Arr, step: float) -> Arr:
    lo, hi = np.percentile(aspect, [1.0, 99.0])
    k0, k1 = np.floor(lo / step) * step, np.ceil(hi / step) * step
    return np.round(np.arange(k0, k1 + step / 2, step), 6)


def bin_samples(sm: Arr, s: GenerationSettings, prof: HandProfile | None = None) -> dict[str, TableStack]:
    """Both kinds from valid samples (rows in :data:`SAMPLE_COLUMNS` order; without the ``prior`` column all
    are grasp-prior samples). Fist-prior samples enter only the total_flexion tables' saturated cells, at or
    above :func:`saturation_flexion_pt` of ``prof`` (needed when there are any)."""
    fist = sm[:, PRIOR_COLUMN] > 0.5 if sm.shape[1] > PRIOR_COLUMN else np.zeros(len(sm), bool)
    fs, sm = sm[fist], sm[~fist]
    area, per, asp, tot, tf, roll, pitch = (sm[:, i] for i in range(7))
    tilt_axes: tuple[str, ...] = ()
    tilt_grid: list[Arr] = []
    tilt_cols: list[int] = []
    if s.tilt_keys_deg:
        tilt_axes, tilt_cols, tilt_grid = ("pitch_deg",), [6], [np.asarray(s.tilt_keys_deg, float)]
    if s.roll_keys_deg:
        tilt_axes, tilt_cols = (*tilt_axes, "roll_deg"), [*tilt_cols, 5]
        tilt_grid = [*tilt_grid, np.asarray(s.roll_keys_deg, float)]
    tilt_vals = [sm[:, c] for c in tilt_cols]
    tf_keys = np.asarray(s.thumb_keys_deg, dtype=float)
    extra, above = None, math.inf
    if len(fs):
        if prof is None:
            raise ValueError("fist-prior samples need the hand profile (for the saturation flexion)")
        extra = (fs[:, 0], fs[:, 1], [fs[:, 3], *(fs[:, c] for c in tilt_cols)], fs[:, 4])
        above = saturation_flexion_pt(prof, s)
    return {
        "total_flexion": bin_tables("total_flexion", area, per, [tot, *tilt_vals], ("thumb_total_deg", *tilt_axes),
                                    [tf_keys, *tilt_grid], tf, s, extra=extra, merge_above=above),
        "thumb_total": bin_tables("thumb_total", area, per, [asp, *tilt_vals], ("aspect", *tilt_axes),
                                  [aspect_keys(asp, s.aspect_step), *tilt_grid], tot, s),
    }


@dataclass
class BuildReport:
    poses: int
    valid: int
    seconds: float
    workers: int
    sampled_fraction: dict[str, float] = field(default_factory=dict)


def build_table_set(prof: HandProfile, cam: CameraProfile, s: GenerationSettings = GenerationSettings(),
                    workers: int | None = None, progress: Callable[[int], None] | None = None,
                    samples: Arr | None = None) -> tuple[TableSet, BuildReport, Arr]:
    """Render, measure and bin a complete table set for ``prof``. Returns (set, report, samples)."""
    t0 = time.perf_counter()
    n_workers = max(1, min(workers or os.cpu_count() or 1, (s.poses + CHUNK - 1) // CHUNK))
    if samples is None:
        samples = render_samples(prof, cam, s, n_workers, progress)
    ok = np.all(np.isfinite(samples), axis=1) & (samples[:, 0] > 0)
    sm = samples[ok]
    if len(sm) < 100:
        raise ValueError(f"only {len(sm)} of {len(samples)} poses gave a silhouette (check the camera/wrist ranges)")
    stacks = bin_samples(sm, s, prof)
    secs = time.perf_counter() - t0
    fist = samples[:, PRIOR_COLUMN] > 0.5 if samples.shape[1] > PRIOR_COLUMN else np.zeros(len(samples), bool)
    gen = {"method": "render", "code_version": f"glovedrv {__version__}", "poses": int(s.poses),
           "valid_poses": int((ok & ~fist).sum()), "fist_prior_poses": int((ok & fist).sum()),
           "seed": int(s.seed), "camera": cam.name,
           "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "seconds": round(secs, 2),
           "settings": s.to_dict()}
    meta = build_meta(prof.name, prof, "metric", gen, stacks)
    rep = BuildReport(int(s.poses), int((ok & ~fist).sum()), secs, n_workers,
                      {k: round(v.sampled_fraction(), 3) for k, v in stacks.items()})
    return TableSet(meta, stacks, None), rep, samples

