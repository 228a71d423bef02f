#!/usr/bin/env python3
"""Benchmark of the temporal strategies (docs/temporal.md): accuracy per motion / finger, filter trade-off, speed.

Every motion of ``profiles/motions`` that makes tips disappear is rendered by the synthetic camera with
a hand a few percent off the profile (``--off``) and sensor noise (``--noise``), run through the front
end once, and the *same* features are then estimated by each path:

- ``tables``: policy ``tables`` (IK, aspect table, tables, hold) -- the thesis per frame;
- ``thesis``: + continuation (§5) and shadow space (§6) exactly as the thesis (other fingers only),
  chosen by the temporal combiner;
- ``best``: + the palm and the finger's own proximal phalanx as occluders, and the posture prior
  (glovedrv.temporal.posture) instead of the equal split for stale hidden fingers.

Printed: mean absolute error (deg, the four joints of a finger) over hidden-finger frames (tip not
detected by the front end) and over all frames, per motion, per finger and overall; per-frame
estimation time (median); the One Euro filter's jitter on a still hand and lag on a fast motion.

    python -m glovedrv.bench.temporal                 # everything (about a minute)
    python -m glovedrv.bench.temporal --motions grasp_ball,open_to_fist --paths thesis,best
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from glovedrv.bench import p90
from glovedrv.bench._cache import cache_dir, load, save
from glovedrv.estimation.strategy import call_strategies
from glovedrv.estimation.tables import load_tables, save_tables
from glovedrv.features.frontend import FrontEnd
from glovedrv.hookspecs import ComponentContext, hookimpl
from glovedrv.joints import FINGERS
from glovedrv.pipeline import EstimationPipeline, build_pipeline
from glovedrv.plugins import collect, get_plugin_manager, register_inline
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.profile.models import HandProfile
from glovedrv.profile.scale import scaled
from glovedrv.render.camera import SyntheticCamera
from glovedrv.render.motion import load_motion, motion_from_dict
from glovedrv.render.options import RenderOptions
from glovedrv.temporal.combiner import BEST_POLICY
from glovedrv.temporal.filters import OneEuroFilter
from glovedrv.temporal.posture import PostureModel, posture_model_for
from glovedrv.types import Frame

MOTIONS = ("open_to_fist", "scissors", "grasp_ball", "thumb_curl", "hidden_motion", "wrist_tilt")
PATHS = ("tables", "thesis", "best")
CACHE = cache_dir("temporal")


# ---------------------------------------------------------------- frames

def truth_profile(prof: HandProfile, off: float) -> HandProfile:
    """The rendered hand: ``off`` longer and ``off / 2`` narrower than the profile the estimator uses."""
    a = prof.anthropometry
    return scaled(prof, a.hand_length_mm * (1 + off), a.hand_breadth_mm * (1 - off / 2), name=f"{prof.name}_off")


def render_features(motion, truth: HandProfile, prof: HandProfile, cam, noise: float, seed: int):
    """[(features, truth angles (5, 4), tip visible fraction (5,))] for one pass of ``motion``."""
    sc = SyntheticCamera(truth, cam, RenderOptions(seed=seed, noise_sigma=noise, blur_px=0.6, background="texture",
                                                   sleeve=True))
    fe = FrontEnd(prof, cam)
    out = []
    for i, t in enumerate(motion.frame_times()):
        r = sc.render(motion.pose_at(t), seq=i)
        frame = Frame(r.image, i, int(round(t * 1e9)), source=f"synthetic:{motion.name}")
        out.append((fe.extract(frame), r.angles_deg.copy(), r.tip_visible_fraction.copy()))
    return out


def frames_for(name: str, truth, prof, cam, args):
    key = CACHE / f"{name}_n{args.noise}_o{args.off}_s{args.seed}.npz"
    cached = None if args.rerender else load(key)
    if cached is not None:
        return cached
    motion = load_motion(name, prof) if not isinstance(name, dict) else motion_from_dict(name, hand=prof)
    data = render_features(motion, truth, prof, cam, args.noise, args.seed)
    save(key, data)
    return data


def tables_for(prof, cam, args):
    """The table set the product uses (find_tables: the user's store, else the shipped set); with
    ``--table-poses N`` a set of N poses built by the current generator and cached (ablations)."""
    if not args.table_poses:
        from glovedrv.estimation.tables import find_tables

        ts = find_tables(prof)
        if ts is not None:
            return ts
        print(f"no table set for {prof.name}: building one with 60000 poses", file=sys.stderr)
        args.table_poses = 60000
    d = CACHE / f"tables_{prof.name}_{args.table_poses}"
    if (d / "tables.yaml").is_file():
        return load_tables(d, prof)
    from glovedrv.estimation.tablegen import GenerationSettings, build_table_set

    print(f"building a table set for {prof.name} ({args.table_poses} poses) -> {d}", file=sys.stderr)
    ts, _, _ = build_table_set(prof, cam, GenerationSettings(poses=args.table_poses), workers=1)
    save_tables(ts, d)
    return load_tables(d, prof)


# ---------------------------------------------------------------- paths

_LOADED: dict[str, PostureModel] = {}


def _load_model(path: str) -> PostureModel:
    """One PostureModel object per file, so every path shares its k-d trees (they are cached per model)."""
    if path not in _LOADED:
        _LOADED[path] = PostureModel.load(path)
    return _LOADED[path]


class _Ablations:
    """The ablation paths, added as policies through the policy hook like any plugin's."""

    @hookimpl
    def glovedrv_register_policies(self, register):
        register("best-nosize", replace(BEST_POLICY, size_adapt=False))
        register("best-nohold", replace(BEST_POLICY, held=()))


def build_path(name: str, prof: HandProfile, cam, tables, posture_model: str | None = None,
               cache_dir: Path | None = CACHE) -> EstimationPipeline:
    """The pipeline of one path, built from the plugins as ``glovedrv run`` builds it (``posture_model``: a
    saved PostureModel .npz to use instead of the cached one, for ablations; ``cache_dir``: where the
    posture model is cached, None for the product's cache). Paths are policies: ``tables``, ``thesis``,
    ``best``, and the ablations ``best-nosize`` (no online size adaptation) and ``best-nohold`` (no held
    group: stale by age only -> tables). glovedrv.bench.heldout uses it too."""
    pm = get_plugin_manager(load_entrypoints=False)
    register_inline(pm, _Ablations(), "bench-ablations")
    settings: dict = {"policy": name}
    if name != "tables":
        settings["posture_model"] = _load_model(posture_model) if posture_model else \
            posture_model_for(prof, cam, cache_dir=cache_dir)
    pipe = build_pipeline(ComponentContext(prof, cam, settings), collect(pm), tables=tables)
    if "posture" in pipe.strategies and name != "tables":  # steady state, as in the daemon's background load
        call_strategies({"posture": pipe.strategies["posture"]}, "prebuild")
        call_strategies({"posture": pipe.strategies["posture"]}, "wait_trees")
    return pipe


def run_path(pipe: EstimationPipeline, frames) -> tuple[np.ndarray, np.ndarray, list[float], list[dict[str, str]]]:
    """(estimates (N, 5, 4), hidden (N, 5) bool, per-frame ms, per-frame sources).

    Accuracy is measured on the combined estimate (unfiltered); the output stage runs too, for the timing.
    The time is what the daemon pays before the datagram: ``after_frame`` runs after it, untimed.
    """
    pipe.reset()
    angles, hidden, ms, sources = [], [], [], []
    for feat, _, _ in frames:
        t0 = time.perf_counter()
        e = pipe.estimate_features(feat)
        pipe.output.process(e if feat.marker is not None else None, seq=feat.seq, timestamp_ns=feat.timestamp_ns)
        ms.append((time.perf_counter() - t0) * 1e3)
        pipe.after_frame()  # the next frame's preparation: after the datagram in the daemon, so not timed
        angles.append(e.angles_deg)
        hidden.append(~np.asarray(feat.tip_visible, dtype=bool))
        sources.append({f: e.fingers[f].source for f in FINGERS})
    return np.array(angles), np.array(hidden), ms, sources


def mae_table(err: np.ndarray, hidden: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
    """err (N, 5) per finger-frame MAE -> (hidden MAE, all MAE, per-finger hidden (5,), per-finger all (5,))."""
    with np.errstate(invalid="ignore"):
        per_h = np.array([err[hidden[:, f], f].mean() if hidden[:, f].any() else np.nan for f in range(5)])
    h = float(err[hidden].mean()) if hidden.any() else float("nan")
    return h, float(err.mean()), per_h, err.mean(axis=0)


def accuracy(args, prof, cam, truth, tables) -> dict[str, list[float]]:
    paths = {p: build_path(p, prof, cam, tables, args.posture_model) for p in args.paths}
    pooled = {p: ([], []) for p in args.paths}
    timing = {p: [] for p in args.paths}
    print(f"\nMAE (deg) of a finger's 4 joints; hidden = tip not detected; hand {args.off:+.0%} off, "
          f"noise sigma {args.noise}")
    hdr = f"{'motion':14s} {'path':7s} {'hidden':>7s} {'all':>6s} {'n_hid':>6s}  " + \
        " ".join(f"{f[:5]:>11s}" for f in FINGERS) + "   (per finger: hidden/all)"
    print(hdr)
    for m in args.motions:
        frames = frames_for(m, truth, prof, cam, args)
        truth_a = np.array([t for _, t, _ in frames])
        for p in args.paths:
            a, hid, ms, src = run_path(paths[p], frames)
            err = np.abs(a - truth_a).mean(axis=2)  # (N, 5)
            h, al, ph, pa = mae_table(err, hid)
            pooled[p][0].append(err)
            pooled[p][1].append(hid)
            timing[p].extend(ms)
            cells = " ".join(f"{x:5.1f}/{y:5.1f}" if np.isfinite(x) else f"{'-':>5s}/{y:5.1f}" for x, y in zip(ph, pa,
                                                                                                          strict=True))
            print(f"{m:14s} {p:7s} {h:7.2f} {al:6.2f} {int(hid.sum()):6d}  {cells}")
            if args.sources:
                used = {}
                for s, hrow in zip(src, hid, strict=True):
                    for f, hh in zip(FINGERS, hrow, strict=True):
                        if hh:
                            used[s[f]] = used.get(s[f], 0) + 1
                print(f"{'':23s}hidden sources: {used}")
    print()
    for p in args.paths:
        err = np.concatenate(pooled[p][0])
        hid = np.concatenate(pooled[p][1])
        h, al, ph, pa = mae_table(err, hid)
        print(f"{'OVERALL':14s} {p:7s} {h:7.2f} {al:6.2f} {int(hid.sum()):6d}  "
              + " ".join(f"{x:5.1f}/{y:5.1f}" for x, y in zip(ph, pa, strict=True)))
    print("\nper-frame time of estimate_features + OutputStage.process (whole hand, features given), ms: "
          "median / p90")
    for p in args.paths:
        ms = timing[p]
        print(f"  {p:7s} {statistics.median(ms):6.3f} / {p90(ms):6.3f}  ({len(ms)} frames)")
    return timing


# ---------------------------------------------------------------- filter trade-off

def still_and_fast(prof, truth, cam, args):
    still = {"name": "still", "fps": 30, "keyframes": [{"t": 0.0, "grasp": {"pip": 20, "thumb_cm": 20}},
                                                       {"t": 3.0, "grasp": {"pip": 20, "thumb_cm": 20}}]}
    fast = {"name": "fast", "fps": 30, "keyframes": [{"t": 0.0, "grasp": {"pip": 0, "thumb_cm": 10}},
                                                     {"t": 0.5, "grasp": {"pip": 0, "thumb_cm": 10}},
                                                     {"t": 0.8, "grasp": {"pip": 90, "thumb_cm": 60}},
                                                     {"t": 1.3, "grasp": {"pip": 90, "thumb_cm": 60}},
                                                     {"t": 1.6, "grasp": {"pip": 0, "thumb_cm": 10}},
                                                     {"t": 2.0, "grasp": {"pip": 0, "thumb_cm": 10}}]}
    out = []
    for spec in (still, fast):
        key = CACHE / f"{spec['name']}_n{args.noise}_o{args.off}_s{args.seed}.npz"
        data = None if args.rerender else load(key)
        if data is None:
            data = render_features(motion_from_dict(spec, hand=prof), truth, prof, cam, args.noise, args.seed)
            save(key, data)
        out.append(data)
    return out


def lag_ms(y: np.ndarray, ref: np.ndarray, fps: float) -> float:
    """Delay (ms) that best aligns ``y`` (N, k) with ``ref`` (N, k): argmin_d mean |y(t) - ref(t - d)|."""
    best, arg = np.inf, 0.0
    t = np.arange(len(ref))
    for d in np.arange(0.0, 8.0, 0.1):
        shifted = np.array([np.interp(t - d, t, ref[:, j]) for j in range(ref.shape[1])]).T
        e = np.abs(y - shifted)[10:].mean()
        if e < best:
            best, arg = e, d
    return arg / fps * 1e3


def filter_tradeoff(args, prof, cam, truth, tables) -> None:
    still, fast = still_and_fast(prof, truth, cam, args)
    est = build_path("best" if "best" in args.paths else args.paths[-1], prof, cam, tables, args.posture_model)
    raw_still = run_path(est, still)[0].reshape(len(still), -1)
    raw_fast = run_path(est, fast)[0].reshape(len(fast), -1)
    truth_fast = np.array([t for _, t, _ in fast]).reshape(len(fast), -1)
    moving = np.ptp(truth_fast, axis=0) > 20  # joints that move in the fast motion
    print("\nOne Euro filter on the estimator output (30 fps): jitter = std over a still hand (3 s), mean over "
          "joints;\nlag = delay that best aligns the output with the unfiltered one on a fast close/open "
          "(90 deg PIP in 0.3 s);\nerr = MAE against the truth on the fast motion")
    print(f"{'min_cutoff_hz':>13s} {'beta':>6s} {'jitter_deg':>10s} {'lag_ms':>7s} {'err_fast':>8s}")
    cfg = prof.temporal.filter
    grid = [(mc, b) for mc in (0.5, 1.0, 3.0) for b in (0.0, 0.02, 0.2)]
    rows = [(None, None), *dict.fromkeys([*grid, (cfg.min_cutoff_hz, cfg.beta)])]
    for mc, b in rows:
        if mc is None:
            ys, yf, label = raw_still, raw_fast, f"{'(none)':>13s} {'':>6s}"
        else:
            f = OneEuroFilter(min_cutoff_hz=mc, beta=b)
            ys = np.array([f.filter(i / 30.0, x) for i, x in enumerate(raw_still)])
            f = OneEuroFilter(min_cutoff_hz=mc, beta=b)
            yf = np.array([f.filter(i / 30.0, x) for i, x in enumerate(raw_fast)])
            label = f"{mc:13.2f} {b:6.3f}"
        jit = float(ys[15:].std(axis=0).mean())
        lag = lag_ms(yf[:, moving], raw_fast[:, moving], 30.0) if mc is not None else 0.0
        err = float(np.abs(yf - truth_fast).mean())
        default = (mc, b) == (cfg.min_cutoff_hz, cfg.beta)
        print(f"{label} {jit:10.3f} {lag:7.1f} {err:8.2f}{'   <- profile default' if default else ''}")


# ---------------------------------------------------------------- main

def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="default_right")
    ap.add_argument("--camera", default="webcam_640x480")
    ap.add_argument("--motions", default=",".join(MOTIONS))
    ap.add_argument("--paths", default=",".join(PATHS))
    ap.add_argument("--noise", type=float, default=3.0, help="sensor noise sigma (8-bit levels)")
    ap.add_argument("--off", type=float, default=0.04, help="rendered hand this much longer (and half narrower)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--table-poses", type=int, default=0,
                    help="build (and cache) a table set of this many poses instead of using the shipped one")
    ap.add_argument("--rerender", action="store_true", help="ignore the cached rendered features")
    ap.add_argument("--sources", action="store_true", help="print which sources answered hidden fingers")
    ap.add_argument("--no-filter", action="store_true", help="skip the filter trade-off")
    ap.add_argument("--posture-model", help="a saved posture model (.npz) instead of the cached one (ablations)")
    args = ap.parse_args(argv)
    args.motions = [m for m in args.motions.split(",") if m]
    args.paths = [p for p in args.paths.split(",") if p]
    prof = load_hand_profile(args.profile)
    cam = load_camera_profile(args.camera)
    truth = truth_profile(prof, args.off)
    tables = tables_for(prof, cam, args)
    accuracy(args, prof, cam, truth, tables)
    if not args.no_filter:
        filter_tradeoff(args, prof, cam, truth, tables)
    return 0


if __name__ == "__main__":
    sys.exit(main())
