"""Generalisation bench: hands, postures, framings and drawings the estimator was not built on.

Per seed it draws everything it renders from its own random generator, nothing of it taken from
``profiles/motions`` or the development benches:

- **hands**: the profile scaled to another length and breadth (each +-12 %), every segment length
  jittered independently (sd 6 %) and every segment radius (finger cross-section, sd 8 %); the
  category ``off10`` is the profile's proportions exactly 10 % larger or smaller (no setup run),
  ``matched`` the profile's own hand;
- **postures** off the synergies, over real-hand ranges: DIP/PIP 0.2-1.0 and MP/PIP 0.3-1.5 per
  finger; a tight ``fist`` (PIP 95-110, MP 60-90, DIP 40-75; drawn within the joint limits),
  ``scissors`` (index and middle out, ring and little curled), a ``ball`` grasp; each reached by a
  1 s motion from an open hand and held 1 s;
- **framings**: ``tips_out`` moves the wrist up and/or toward the camera so the open hand's
  fingertips leave the top of the image during the motion;
- **appearance**: skin tone, light direction, marker size, blur, motion blur, sensor noise, JPEG,
  textured background, brightness (render options, glovedrv.render.options).

The front end's features are computed once per (category, pose, seed) and cached (``--cache``, default
``$XDG_CACHE_HOME/glovedrv/bench/generalise``; ``.npz`` files, glovedrv.bench._cache);
the same frames then go through ``glovedrv estimate``'s pipeline (glovedrv.pipeline, One Euro filter
on) with ``--policy thesis`` and ``--policy best``. Printed per category and pose, the median over
seeds of: **hidden** -- mean absolute error of the flexion joints (long fingers MP, PIP, DIP; thumb
CM palmar, MP, IP) of the fingers whose tip the front end did not detect, over the held frames
(the last 0.5 s); **all** -- all 20 joints over the whole motion; **none** -- frames in which some
finger's source was ``none`` or the hand was reported lost while the marker was detected.

    python -m glovedrv.bench.generalise                      # reported seeds (held out)
    python -m glovedrv.bench.generalise --seeds dev          # development seeds (tune on these only)
    python -m glovedrv.bench.generalise --categories off10 --poses fist --paths best --seeds 101,102
    python -m glovedrv.bench.generalise --quick              # one pose per category, two seeds
    python -m glovedrv.bench.generalise --seeds dev --joints # and the hidden MAE per joint under each row
    python -m glovedrv.bench.generalise --no-online-size     # without the online hand size
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from glovedrv.bench import p90
from glovedrv.bench._cache import cache_dir, load, save
from glovedrv.features.frontend import FrontEnd
from glovedrv.joints import FINGERS
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.profile.scale import scaled
from glovedrv.render.camera import SyntheticCamera
from glovedrv.render.motion import motion_from_dict
from glovedrv.render.options import RenderOptions
from glovedrv.types import Features, Frame

CACHE = cache_dir("generalise")
CATEGORIES = ("matched", "individual", "off10", "tips_out")
POSES = ("fist", "scissors", "ball")
PATHS = ("thesis", "best")
DEV_SEEDS = (101, 102, 103, 104)  # tune on these
REPORT_SEEDS = (201, 202, 203, 204, 205)  # report these; never tune on them
FPS = 30.0
HOLD_FROM_S = 1.5  # held-pose frames: t >= this (the motion reaches the pose at 1.0 s, ends at 2.0 s)
FLEX = (0, 2, 3)  # flexion joints of every finger row (thumb cm_palmar, mp, ip; fingers mp_flex, pip, dip)
SKIN_TONES_BGR = ((150, 178, 228), (120, 150, 205), (100, 132, 190), (80, 108, 160), (62, 86, 128))


# ---------------------------------------------------------------- what one seed draws

def _finger(rng: np.random.Generator, pip: tuple[float, float], mp_per_pip: tuple[float, float] = (0.3, 1.5),
            dip_per_pip: tuple[float, float] = (0.2, 1.0), abd: float = 0.0) -> dict[str, float]:
    p = float(rng.uniform(*pip))
    return {"mp_flex": float(min(90.0, p * rng.uniform(*mp_per_pip))), "mp_abd": abd,
            "pip": min(p, 100.0), "dip": float(min(80.0, p * rng.uniform(*dip_per_pip)))}


def held_pose(pose: str, rng: np.random.Generator) -> dict[str, dict[str, float]]:
    """Angles (degrees, the standard joint names) of the pose to hold, off the synergies."""
    if pose == "fist":  # tight: PIP 95-110, MP 60-90, DIP 40-75 (rendered within the profile's limits)
        out = {f: {"mp_flex": float(rng.uniform(60, 90)), "mp_abd": 0.0, "pip": float(min(100.0, rng.uniform(95, 110))),
                   "dip": float(rng.uniform(40, 75))} for f in FINGERS[1:]}
        out["thumb"] = {"cm_palmar": float(rng.uniform(40, 65)), "cm_radial": float(rng.uniform(30, 50)),
                        "mp": float(rng.uniform(30, 55)), "ip": float(rng.uniform(25, 60))}
    elif pose == "scissors":  # index and middle extended (spread), ring and little curled
        out = {"index": _finger(rng, (0, 15), (0.3, 1.5), (0.2, 1.0), float(rng.uniform(3, 10))),
               "middle": _finger(rng, (0, 15), (0.3, 1.5), (0.2, 1.0), float(rng.uniform(-8, -2))),
               "ring": _finger(rng, (80, 105)), "little": _finger(rng, (80, 105))}
        out["thumb"] = {"cm_palmar": float(rng.uniform(45, 65)), "cm_radial": float(rng.uniform(30, 45)),
                        "mp": float(rng.uniform(30, 50)), "ip": float(rng.uniform(25, 50))}
    elif pose == "ball":  # a ball in the hand: every finger part-way, each its own way
        out = {f: _finger(rng, (35, 75), abd=float(a)) for f, a in zip(FINGERS[1:], (4, 0, -3, -6), strict=True)}
        out["thumb"] = {"cm_palmar": float(rng.uniform(45, 70)), "cm_radial": float(rng.uniform(20, 40)),
                        "mp": float(rng.uniform(15, 35)), "ip": float(rng.uniform(10, 30))}
    else:
        raise ValueError(f"unknown pose {pose!r}")
    return out


def open_pose(rng: np.random.Generator) -> dict[str, dict[str, float]]:
    out = {f: {"mp_flex": float(rng.uniform(0, 10)), "mp_abd": float(a + rng.uniform(-2, 2)),
               "pip": float(rng.uniform(0, 10)), "dip": float(rng.uniform(0, 8))}
           for f, a in zip(FINGERS[1:], (4, 0, -3, -6), strict=True)}
    out["thumb"] = {"cm_palmar": float(rng.uniform(5, 20)), "cm_radial": float(rng.uniform(10, 25)),
                    "mp": float(rng.uniform(0, 10)), "ip": float(rng.uniform(0, 10))}
    return out


def _jitter(data: dict[str, Any], rng: np.random.Generator, len_sd: float, rad_sd: float) -> None:
    for g in data["fingers"].values():
        g["lengths_mm"] = {k: round(v * float(np.clip(1 + rng.normal(0, len_sd), 0.8, 1.2)), 2)
                           for k, v in g["lengths_mm"].items()}
        g["radii_mm"] = {k: round(v * float(np.clip(1 + rng.normal(0, rad_sd), 0.75, 1.25)), 2)
                         for k, v in g["radii_mm"].items()}


def seed_hand(prof: HandProfile, category: str, seed: int) -> HandProfile:
    """The hand rendered for ``category`` and ``seed`` (its skin tone and marker size drawn too)."""
    rng = np.random.default_rng([seed, 11])
    a = prof.anthropometry
    if category == "matched":
        base = prof
    elif category == "off10":
        k = 1.10 if seed % 2 else 0.90
        base = scaled(prof, a.hand_length_mm * k, a.hand_breadth_mm * k, name=f"{prof.name}_off{seed}")
    else:
        base = scaled(prof, a.hand_length_mm * (1 + rng.uniform(-0.12, 0.12)),
                      a.hand_breadth_mm * (1 + rng.uniform(-0.12, 0.12)), name=f"{prof.name}_ind{seed}")
    data = base.model_dump(mode="python")
    if category in ("individual", "tips_out"):
        _jitter(data, rng, 0.06, 0.08)
    data["skin"]["color_bgr"] = list(SKIN_TONES_BGR[int(rng.integers(len(SKIN_TONES_BGR)))])
    data["markers"]["tips"]["radius_mm"] = round(prof.markers.tips.radius_mm * float(rng.uniform(0.75, 1.25)), 2)
    return HandProfile.model_validate(data)


def seed_options(seed: int) -> RenderOptions:
    rng = np.random.default_rng([seed, 22])
    return RenderOptions(seed=seed, noise_sigma=float(rng.uniform(1.5, 6)), blur_px=float(rng.uniform(0.2, 1.0)),
                         brightness=float(rng.uniform(0.75, 1.25)), background="texture", sleeve=True,
                         light_deg=float(rng.uniform(0, 360)), motion_blur_px=float(rng.uniform(0, 4)),
                         motion_blur_deg=float(rng.uniform(0, 180)), jpeg_quality=int(rng.integers(55, 95)))


def seed_wrist(category: str, seed: int) -> dict[str, list[float]]:
    rng = np.random.default_rng([seed, 33])
    rot = [float(rng.uniform(-8, 8)), float(rng.uniform(-10, 10)), float(rng.uniform(-10, 10))]
    if category == "tips_out":  # higher (fingertips off the top), closer, or both
        kind = int(rng.integers(3))
        y = -float(rng.uniform(40, 60)) if kind != 1 else -float(rng.uniform(10, 25))
        z = float(rng.uniform(270, 300)) if kind != 0 else float(rng.uniform(340, 370))
        return {"position_mm": [float(rng.uniform(-15, 15)), y, z], "rotation_deg": rot}
    return {"position_mm": [float(rng.uniform(-15, 15)), float(rng.uniform(-10, 10)), float(rng.uniform(330, 380))],
            "rotation_deg": rot}


# ---------------------------------------------------------------- rendering

@dataclass(frozen=True)
class RenderedMotion:
    features: list[Features]
    truth_deg: np.ndarray  # (N, 5, 4) rendered angles
    times_s: np.ndarray  # (N,)


def render_sequence(category: str, pose: str, seed: int, prof: HandProfile, cam: CameraProfile,
                    cache: Path | None = CACHE, rerender: bool = False) -> RenderedMotion:
    key = cache / f"{category}_{pose}_s{seed}.npz" if cache is not None else None
    cached = load(key) if key is not None and not rerender else None
    if cached is not None:
        return RenderedMotion(cached["features"], cached["truth_deg"], cached["times_s"])
    rng = np.random.default_rng([seed, 44, POSES.index(pose)])
    held = held_pose(pose, rng)
    spec = {"name": f"{category}_{pose}", "fps": FPS, "wrist": seed_wrist(category, seed),
            "keyframes": [{"t": 0.0, "angles_deg": open_pose(rng)}, {"t": 1.0, "angles_deg": held},
                          {"t": 2.0, "angles_deg": held}]}
    motion = motion_from_dict(spec, path=f"<generalise:{category}_{pose}>", hand=prof)
    sc = SyntheticCamera(seed_hand(prof, category, seed), cam, seed_options(seed))
    fe = FrontEnd(prof, cam)
    feats, truth, times = [], [], []
    for i, t in enumerate(motion.frame_times()):
        r = sc.render(motion.pose_at(t), seq=i)
        frame = Frame(r.image, i, int(round(t * 1e9)), source=f"generalise:{category}_{pose}")
        feats.append(replace(fe.extract(frame), mask=None))  # no strategy reads the mask: not cached
        truth.append(r.angles_deg.copy())
        times.append(t)
    seq = RenderedMotion(feats, np.array(truth), np.array(times))
    if key is not None:
        save(key, {"features": feats, "truth_deg": seq.truth_deg, "times_s": seq.times_s})
    return seq


# ---------------------------------------------------------------- estimation

class Replay:
    """A feature extractor that hands back stored features (the pipeline's front end, replaced)."""

    name = "replay"

    def __init__(self) -> None:
        self.features: list[Features] = []

    def extract(self, frame: Frame) -> Features:
        return self.features[frame.seq]

    def reset(self) -> None:
        pass


def build(policy: str, prof: HandProfile, cam: CameraProfile, online_size: bool | None = None) -> Any:
    """``glovedrv estimate``'s pipeline for ``policy``, fed from a :class:`Replay` (``online_size``: the setting,
    None its default)."""
    from glovedrv.hookspecs import ComponentContext
    from glovedrv.pipeline import build_pipeline
    from glovedrv.plugins import collect, get_plugin_manager

    pipe = build_pipeline(ComponentContext(prof, cam, {"policy": policy, "online_size": online_size}),
                          collect(get_plugin_manager()))
    pipe.extractor = Replay()
    pipe.warm_up()
    return pipe


@dataclass(frozen=True)
class Score:
    hidden_deg: float  # NaN when no finger was hidden in the held frames
    all_deg: float
    none_frames: int
    ms: list[float]
    # hidden MAE per flexion joint: long fingers MP, PIP, DIP, then the thumb's CM palmar, MP, IP (NaN: none hidden)
    hidden_joints_deg: tuple[float, ...] = (math.nan,) * 6


def score(pipe: Any, seq: RenderedMotion) -> Score:
    pipe.reset()
    pipe.extractor.features = seq.features
    est, ms, none = [], [], 0
    for f in seq.features:
        frame = Frame(np.zeros((1, 1, 3), np.uint8), f.seq, f.timestamp_ns, source="replay")
        t0 = time.perf_counter()
        e = pipe.process(frame)
        ms.append((time.perf_counter() - t0) * 1e3)
        est.append(e.angles_deg)
        if f.marker is not None and (not e.hand_present or any(s.source == "none" for s in e.fingers.values())):
            none += 1
    a = np.array(est)
    err = np.abs(a - seq.truth_deg)
    held = seq.times_s >= HOLD_FROM_S - 1e-9
    hid = np.array([~np.asarray(f.tip_visible, bool) for f in seq.features])[held]  # (H, 5)
    eh = err[held][:, :, FLEX].mean(axis=2)  # (H, 5)
    hidden = float(eh[hid].mean()) if hid.any() else float("nan")
    ej = err[held][:, :, FLEX]  # (H, 5, 3)
    joints = [float(ej[:, 1:][hid[:, 1:]][:, j].mean()) if hid[:, 1:].any() else math.nan for j in range(3)]
    joints += [float(ej[:, 0][hid[:, 0]][:, j].mean()) if hid[:, 0].any() else math.nan for j in range(3)]
    return Score(hidden, float(err.mean()), none, ms, tuple(joints))


def _med(xs: list[float]) -> float:
    xs = [x for x in xs if np.isfinite(x)]
    return statistics.median(xs) if xs else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="default_right")
    ap.add_argument("--camera", default="webcam_640x480")
    ap.add_argument("--categories", default=",".join(CATEGORIES))
    ap.add_argument("--poses", default=",".join(POSES))
    ap.add_argument("--paths", default=",".join(PATHS))
    ap.add_argument("--seeds", default="report", help="'report' (held out), 'dev', or a comma list")
    ap.add_argument("--cache", default=str(CACHE), help="where the front end's features are cached")
    ap.add_argument("--rerender", action="store_true")
    ap.add_argument("--quick", action="store_true", help="one pose per category (fist), development seeds 101, 102")
    ap.add_argument("--joints", action="store_true",
                    help="under each row, per path: the hidden MAE per joint (long fingers MP / PIP / DIP, "
                         "thumb CM palmar / MP / IP), median over seeds")
    ap.add_argument("--no-online-size", action="store_true",
                    help="estimate without the online hand size (the setting online_size: false)")
    args = ap.parse_args(argv)
    if args.quick:
        args.poses, args.seeds = "fist", "101,102"
    cats = [c for c in args.categories.split(",") if c]
    poses = [p for p in args.poses.split(",") if p]
    paths = [p for p in args.paths.split(",") if p]
    for what, got, known in (("category", cats, CATEGORIES), ("pose", poses, POSES), ("path", paths, PATHS)):
        bad = [g for g in got if g not in known]
        if bad:
            ap.error(f"unknown {what} {', '.join(bad)} (choose from {', '.join(known)})")
    seeds = {"report": REPORT_SEEDS, "dev": DEV_SEEDS}.get(args.seeds) or tuple(int(s) for s in args.seeds.split(","))
    prof = load_hand_profile(args.profile)
    cam = load_camera_profile(args.camera)
    pipes = {p: build(p, prof, cam, False if args.no_online_size else None) for p in paths}
    timing: dict[str, list[float]] = {p: [] for p in paths}
    print(f"generalise: seeds {list(seeds)}; degrees, median over seeds; hidden = flexion joints of undetected "
          f"tips at the held pose; all = 20 joints over the motion; none = frames with a finger 'none' / no hand "
          f"while the marker was seen (sum)")
    head = " ".join(f"{p + ' hid':>11s} {p + ' all':>11s}" for p in paths)
    print(f"{'category':11s} {'pose':9s} {head} {'none':>5s}")
    for c in cats:
        for pz in poses:
            seqs = [render_sequence(c, pz, s, prof, cam, Path(args.cache), args.rerender) for s in seeds]
            cells, none, joints = [], 0, []
            for p in paths:
                sc = [score(pipes[p], q) for q in seqs]
                for s in sc:
                    timing[p].extend(s.ms)
                none += sum(s.none_frames for s in sc)
                cells.append(f"{_med([s.hidden_deg for s in sc]):11.2f} {_med([s.all_deg for s in sc]):11.2f}")
                per = [_med([s.hidden_joints_deg[j] for s in sc]) for j in range(6)]
                joints.append(f"{'':11s} {'':9s} {p}: long MP / PIP / DIP {per[0]:.1f} / {per[1]:.1f} / "
                              f"{per[2]:.1f}, thumb CM / MP / IP {per[3]:.1f} / {per[4]:.1f} / {per[5]:.1f}")
            print(f"{c:11s} {pz:9s} {' '.join(cells)} {none:5d}", flush=True)
            if args.joints:
                print("\n".join(joints), flush=True)
    for p in paths:
        ms = timing[p]
        print(f"{p}: estimate per frame (after the front end) median {statistics.median(ms):.3f} ms, "
              f"p90 {p90(ms):.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
