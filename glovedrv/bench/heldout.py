#!/usr/bin/env python3
"""Held-out accuracy benchmark of hidden-joint estimation (docs/estimation.md, "Held-out benchmark").

The development benches (glovedrv.bench.estimation, glovedrv.bench.temporal) use the motions of
``profiles/motions`` and one hand 4 % off the profile: the estimator was tuned on them. This bench
is the check against that: everything it renders is defined here and was not used to tune anything.

- **Motions** (:data:`MOTIONS`, keyframed here): a fist held at the flexion limits; a fist closing
  off the synergies (DIP 0.5-0.9 x PIP, MP off the S cubic); a loose power grasp; a pinch; a
  pointing hand; the thumb tucked under the fingers; a small ball; slow scissors with the wrist
  tilting.
- **Hands**: per seed, the profile scaled to another length and breadth (+-8 %) *and* every
  segment length and radius jittered independently (sd 4 %), so proportions differ, not only size.
- **Imaging**: per seed, sensor noise sigma 2-6, blur 0.3-1.2 px, brightness 0.7-1.3, textured
  background and a sleeve.

The features are computed once per (motion, seed) by the front end, cached in ``--cache``, and
the *same* frames go through the ``thesis`` path (tables + §5 continuation + §6 shadow, policy
thesis) and the ``best`` path (policy best; ablations ``best-nosize``: best without the size adaptation,
``best-nohold``: without the held group),
built as glovedrv.bench.temporal builds them, with the table set the estimator really uses
(``find_tables``: the shipped set). Printed: per motion, hidden-joint MAE (the four joints of
fingers whose tip the front end did not detect) and all-joint MAE, the median over seeds; then
the pooled figures over all motions and seeds, and the per-frame estimation time.

    python -m glovedrv.bench.heldout                       # 3 seeds, all motions (a few minutes first time)
    python -m glovedrv.bench.heldout --seeds 11,12 --motions fist_hold,pinch --paths best
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from glovedrv.bench import p90
from glovedrv.bench._cache import cache_dir, load, save
from glovedrv.estimation.tables import find_tables
from glovedrv.features.frontend import FrontEnd
from glovedrv.joints import FINGERS
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.profile.models import HandProfile
from glovedrv.profile.scale import scaled
from glovedrv.render.camera import SyntheticCamera
from glovedrv.render.motion import motion_from_dict
from glovedrv.render.options import RenderOptions
from glovedrv.types import Frame

CACHE = cache_dir("heldout")
PATHS = ("thesis", "best")
SEEDS = (11, 12, 13)


def _f(mp: float, pip: float, dip: float, abd: float = 0.0) -> dict[str, float]:
    return {"mp_flex": mp, "mp_abd": abd, "pip": pip, "dip": dip}


def _t(cm: float, rad: float, mp: float, ip: float) -> dict[str, float]:
    return {"cm_palmar": cm, "cm_radial": rad, "mp": mp, "ip": ip}


# MP abduction: + spreads the index away from the middle finger, - the ring and little fingers
OPEN = {"thumb": _t(10, 15, 5, 5), "index": _f(5, 5, 3, 4), "middle": _f(5, 5, 3), "ring": _f(5, 5, 3, -3),
        "little": _f(5, 5, 3, -6)}
FIST_LIMIT = {"thumb": _t(55, 40, 45, 55), "index": _f(90, 100, 75), "middle": _f(90, 100, 78),
              "ring": _f(88, 100, 72), "little": _f(90, 100, 70)}
MOTIONS: dict[str, dict[str, Any]] = {
    "fist_hold": {"keyframes": [
        {"t": 0.0, "angles_deg": OPEN}, {"t": 0.8, "angles_deg": FIST_LIMIT}, {"t": 2.8, "angles_deg": FIST_LIMIT},
        {"t": 3.2, "angles_deg": FIST_LIMIT, "wrist": {"rotation_deg": [8, -10, 5]}}]},
    "fist_offsyn": {"keyframes": [  # DIP 0.5-0.9 x PIP, MP leading or lagging the S cubic
        {"t": 0.0, "angles_deg": OPEN},
        {"t": 1.0, "angles_deg": {"index": _f(70, 40, 20), "middle": _f(65, 45, 30), "ring": _f(20, 60, 50),
                                  "little": _f(25, 55, 45), "thumb": _t(30, 25, 20, 15)}},
        {"t": 2.0, "angles_deg": {"index": _f(85, 80, 45), "middle": _f(80, 85, 70), "ring": _f(60, 90, 80),
                                  "little": _f(70, 85, 50), "thumb": _t(50, 35, 35, 30)}},
        {"t": 3.0, "angles_deg": {"index": _f(88, 95, 60), "middle": _f(85, 95, 80), "ring": _f(80, 98, 75),
                                  "little": _f(85, 92, 55), "thumb": _t(55, 40, 40, 40)}}]},
    "loose_power": {"keyframes": [
        {"t": 0.0, "angles_deg": OPEN},
        {"t": 1.2, "angles_deg": {"index": _f(45, 60, 35), "middle": _f(50, 65, 40), "ring": _f(50, 62, 38),
                                  "little": _f(55, 58, 36), "thumb": _t(45, 35, 25, 20)}},
        {"t": 2.6, "angles_deg": {"index": _f(48, 62, 36), "middle": _f(52, 66, 42), "ring": _f(52, 65, 40),
                                  "little": _f(58, 60, 38), "thumb": _t(48, 35, 28, 22)}}]},
    "pinch": {"keyframes": [  # thumb and index meet; the other fingers half curled behind
        {"t": 0.0, "angles_deg": OPEN},
        {"t": 1.2, "angles_deg": {"index": _f(55, 50, 30), "middle": _f(40, 55, 35), "ring": _f(45, 65, 40),
                                  "little": _f(50, 70, 45), "thumb": _t(60, 30, 25, 20)}},
        {"t": 2.6, "angles_deg": {"index": _f(58, 52, 30), "middle": _f(42, 58, 36), "ring": _f(48, 68, 42),
                                  "little": _f(55, 72, 46), "thumb": _t(62, 32, 26, 22)}}]},
    "pointing": {"keyframes": [
        {"t": 0.0, "angles_deg": OPEN},
        {"t": 1.2, "angles_deg": {"index": _f(5, 5, 3), "middle": _f(85, 95, 60), "ring": _f(85, 98, 65),
                                  "little": _f(88, 95, 62), "thumb": _t(50, 35, 40, 35)}},
        {"t": 2.6, "angles_deg": {"index": _f(10, 8, 5), "middle": _f(88, 98, 62), "ring": _f(88, 100, 66),
                                  "little": _f(90, 96, 64), "thumb": _t(52, 35, 42, 38)}}]},
    "thumb_tuck": {"keyframes": [  # thumb curls under the palm, fingers loosely curled over it
        {"t": 0.0, "angles_deg": OPEN},
        {"t": 1.2, "angles_deg": {"index": _f(40, 45, 25), "middle": _f(40, 45, 28), "ring": _f(42, 48, 30),
                                  "little": _f(45, 50, 30), "thumb": _t(85, 50, 50, 60)}},
        {"t": 2.6, "angles_deg": {"index": _f(42, 48, 26), "middle": _f(42, 48, 30), "ring": _f(45, 50, 32),
                                  "little": _f(48, 52, 32), "thumb": _t(88, 55, 55, 70)}}]},
    "ball_small": {"keyframes": [
        {"t": 0.0, "grasp": {"pip": 0, "thumb_cm": 10}},
        {"t": 1.2, "grasp": {"pip": [68, 72, 72, 75], "thumb_cm": 58, "abd": 3}},
        {"t": 2.6, "grasp": {"pip": [70, 74, 73, 78], "thumb_cm": 60, "abd": 3}}]},
    "scissors_tilt": {"keyframes": [  # index + middle extended, slowly, while the wrist tilts
        {"t": 0.0, "angles_deg": OPEN, "wrist": {"rotation_deg": [0, 0, 0]}},
        {"t": 1.5, "angles_deg": {"index": _f(5, 5, 3, 8), "middle": _f(5, 5, 3, -6), "ring": _f(80, 95, 60),
                                  "little": _f(82, 92, 58), "thumb": _t(55, 40, 40, 40)},
         "wrist": {"rotation_deg": [10, -20, 0]}},
        {"t": 3.0, "wrist": {"rotation_deg": [-15, 20, 10]}},
        {"t": 4.0, "wrist": {"rotation_deg": [0, 0, 0]}}]},
}


# ---------------------------------------------------------------- hands and imaging

def heldout_hand(prof: HandProfile, seed: int) -> HandProfile:
    """The profile at another length / breadth (+-8 %), every segment length and radius jittered (sd 4 %)."""
    rng = np.random.default_rng([seed, 101])
    a = prof.anthropometry
    base = scaled(prof, a.hand_length_mm * (1 + rng.uniform(-0.08, 0.08)),
                  a.hand_breadth_mm * (1 + rng.uniform(-0.08, 0.08)), name=f"{prof.name}_heldout{seed}")
    data = base.model_dump(mode="python")
    for g in data["fingers"].values():
        g["lengths_mm"] = {k: round(v * float(np.clip(1 + rng.normal(0, 0.04), 0.9, 1.1)), 2)
                           for k, v in g["lengths_mm"].items()}
        g["radii_mm"] = {k: round(v * float(np.clip(1 + rng.normal(0, 0.04), 0.9, 1.1)), 2)
                         for k, v in g["radii_mm"].items()}
    return HandProfile.model_validate(data)


def heldout_options(seed: int) -> RenderOptions:
    rng = np.random.default_rng([seed, 202])
    return RenderOptions(seed=seed, noise_sigma=float(rng.uniform(2, 6)), blur_px=float(rng.uniform(0.3, 1.2)),
                         brightness=float(rng.uniform(0.7, 1.3)), background="texture", sleeve=True)


def render_features(name: str, seed: int, prof: HandProfile, cam, rerender: bool, cache: Path):
    """[(features, truth angles (5, 4))] of motion ``name`` rendered with the held-out hand of ``seed``."""
    key = cache / f"{name}_s{seed}.npz"
    cached = None if rerender else load(key)
    if cached is not None:
        return cached
    spec = {"name": name, "fps": 30, "wrist": {"position_mm": [0, 0, 360], "rotation_deg": [0, 0, 0]},
            **MOTIONS[name]}
    motion = motion_from_dict(spec, path=f"<heldout:{name}>", hand=prof)
    sc = SyntheticCamera(heldout_hand(prof, seed), cam, heldout_options(seed))
    fe = FrontEnd(prof, cam)
    out = []
    for i, t in enumerate(motion.frame_times()):
        r = sc.render(motion.pose_at(t), seq=i)
        frame = Frame(r.image, i, int(round(t * 1e9)), source=f"heldout:{name}")
        out.append((fe.extract(frame), r.angles_deg.copy()))
    save(key, out)
    return out


# ---------------------------------------------------------------- paths

def build_path(name: str, prof: HandProfile, cam, tables, posture_model: str | None = None):
    """glovedrv.bench.temporal's paths (thesis, best, best-nosize, best-nohold), with the product's posture cache."""
    from glovedrv.bench.temporal import build_path as temporal_path

    return temporal_path(name, prof, cam, tables, posture_model, cache_dir=None)


def run_path(pipe, frames) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """(finger-frame MAE (N, 5), hidden (N, 5) bool, per-frame ms) of a pipeline on features."""
    pipe.reset()
    err, hidden, ms = [], [], []
    for feat, truth in frames:
        t0 = time.perf_counter()
        e = pipe.estimate_features(feat)
        ms.append((time.perf_counter() - t0) * 1e3)
        pipe.after_frame()  # after the datagram in the daemon: not timed
        err.append(np.abs(e.angles_deg - truth).mean(axis=1))
        hidden.append(~np.asarray(feat.tip_visible, dtype=bool))
    return np.array(err), np.array(hidden), ms


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="default_right")
    ap.add_argument("--camera", default="webcam_640x480")
    ap.add_argument("--motions", default=",".join(MOTIONS))
    ap.add_argument("--paths", default=",".join(PATHS))
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)))
    ap.add_argument("--cache", default=str(CACHE), help="where rendered features are cached")
    ap.add_argument("--rerender", action="store_true")
    ap.add_argument("--posture-model", help="a saved posture model (.npz) instead of the cached one (ablations)")
    args = ap.parse_args(argv)
    motions = [m for m in args.motions.split(",") if m]
    unknown = [m for m in motions if m not in MOTIONS]
    if unknown:
        ap.error(f"unknown motion(s) {', '.join(unknown)} (choose from {', '.join(MOTIONS)})")
    paths = [p for p in args.paths.split(",") if p]
    seeds = [int(s) for s in args.seeds.split(",") if s]
    prof = load_hand_profile(args.profile)
    cam = load_camera_profile(args.camera)
    tables = find_tables(prof)
    est = {p: build_path(p, prof, cam, tables, args.posture_model) for p in paths}
    pooled: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {p: [] for p in paths}
    timing: dict[str, list[float]] = {p: [] for p in paths}
    print(f"held-out: seeds {seeds}; MAE (deg) of a finger's 4 joints; hidden = tip not detected; median over seeds")
    print(f"{'motion':14s} {'path':11s} {'hidden':>7s} {'all':>6s} {'n_hid':>6s}   per-finger hidden (pooled)")
    for m in motions:
        per_seed = {p: [] for p in paths}
        for s in seeds:
            frames = render_features(m, s, prof, cam, args.rerender, Path(args.cache))
            for p in paths:
                err, hid, ms = run_path(est[p], frames)
                pooled[p].append((err, hid))
                per_seed[p].append((err, hid))
                timing[p].extend(ms)
        for p in paths:
            hs = [float(e[h].mean()) for e, h in per_seed[p] if h.any()]
            al = [float(e.mean()) for e, _ in per_seed[p]]
            e_all = np.concatenate([e for e, _ in per_seed[p]])
            h_all = np.concatenate([h for _, h in per_seed[p]])
            fing = " ".join(f"{f[:5]}={e_all[h_all[:, j], j].mean():5.1f}" if h_all[:, j].any() else f"{f[:5]}=  -  "
                            for j, f in enumerate(FINGERS))
            hm = statistics.median(hs) if hs else float("nan")
            print(f"{m:14s} {p:11s} {hm:7.2f} {statistics.median(al):6.2f} {int(h_all.sum()):6d}   {fing}")
    print()
    for p in paths:
        e_all = np.concatenate([e for e, _ in pooled[p]])
        h_all = np.concatenate([h for _, h in pooled[p]])
        ms = timing[p]
        print(f"{'OVERALL':14s} {p:11s} {e_all[h_all].mean():7.2f} {e_all.mean():6.2f} {int(h_all.sum()):6d}   "
              f"estimate median {statistics.median(ms):.3f} ms, p90 {p90(ms):.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
