"""Accuracy and speed of pose estimation through the whole synthetic path.

    python -m glovedrv.bench.estimation [--profile default_right] [--tables DIR] [--poses 40] [--seed 7]

Held-out poses (their own seeds; not the table-generation poses, and not exactly
on the synergies) are rendered with a *different* hand -- every segment length and
radius of the profile jittered by a few percent (``--jitter``, default 4 % sd,
clipped at 2 sd) -- with sensor noise on, then go through the front end
(glovedrv.features.FrontEnd) and the pipeline (policy ``tables``) built for the *profile*. Printed per
pose set: mean absolute error of the hidden fingers' joints and of all 20 joints
(deg), how many fingers were hidden, and the sources used. Speed: the median of
``EstimationPipeline.estimate_features`` over all frames, repeated ``--repeat`` times (after the front end).

Pose sets (angles deg; each value drawn uniformly in the range, per pose):
- fist: PIP 90..100, MP 80..90, DIP 55..75, abd +-3; thumb CM 40..60, radial 20..40, MP 35..50, IP 40..60
- scissors: index, middle PIP 0..10, MP 0..10, DIP 0..8, abd +-(5..15) (a V); ring, little as the fist;
  thumb as the fist
- ball: PIP 35..60, MP 30..55, DIP 20..45, abd +-8; thumb CM 45..75, radial 30..50, MP 15..35, IP 10..35
- random: tablegen.sample_poses with an unseen seed and 8 deg of synergy scatter
Wrist: roll, pitch +-20, yaw +-20, distance 280..420 mm, the hand's middle within +-20 mm of the optical axis.
The thesis (real hand vs a sensor glove): fist 8.33, scissors 20.65, ball 29.12 deg (hidden joints).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from glovedrv.estimation import find_tables, load_tables, save_tables
from glovedrv.estimation.tablegen import HAND_CENTRE_PER_LENGTH, GenerationSettings, build_table_set, sample_poses
from glovedrv.features.frontend import FrontEnd
from glovedrv.geometry import hand_rotation
from glovedrv.hookspecs import ComponentContext
from glovedrv.joints import FINGERS
from glovedrv.pipeline import build_pipeline
from glovedrv.plugins import collect, get_plugin_manager
from glovedrv.pose import Pose, WristPose
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.profile.models import HandProfile
from glovedrv.render import RenderOptions, SyntheticCamera
from glovedrv.types import Frame

THESIS = {"fist": 8.33, "scissors": 20.65, "ball": 29.12}


def jittered(prof: HandProfile, sd: float, rng: np.random.Generator) -> HandProfile:
    """The profile with every segment length and radius scaled by 1 + N(0, sd) (clipped at 2 sd)."""
    d = prof.model_dump(mode="python")
    for g in d["fingers"].values():
        for part in ("lengths_mm", "radii_mm"):
            for k in g[part]:
                g[part][k] = round(g[part][k] * (1.0 + float(np.clip(rng.normal(0, sd), -2 * sd, 2 * sd))), 2)
    d["name"] = prof.name + "_jittered"
    return HandProfile.model_validate(d)


def u(rng: np.random.Generator, lo: float, hi: float, n: int | tuple[int, ...]) -> np.ndarray:
    return rng.uniform(lo, hi, n)


def fist_like(rng: np.random.Generator, n: int, a: np.ndarray, fingers: list[int]) -> None:
    for i in fingers:
        a[:, i] = np.column_stack([u(rng, 80, 90, n), u(rng, -3, 3, n), u(rng, 90, 100, n), u(rng, 55, 75, n)])


def thumb_wrapped(rng: np.random.Generator, n: int, a: np.ndarray) -> None:
    a[:, 0] = np.column_stack([u(rng, 40, 60, n), u(rng, 20, 40, n), u(rng, 35, 50, n), u(rng, 40, 60, n)])


def pose_set(name: str, prof: HandProfile, n: int, rng: np.random.Generator) -> np.ndarray:
    a = np.zeros((n, 5, 4))
    if name == "fist":
        fist_like(rng, n, a, [1, 2, 3, 4])
        thumb_wrapped(rng, n, a)
    elif name == "scissors":
        for i, sign in ((1, 1.0), (2, -1.0)):
            a[:, i] = np.column_stack([u(rng, 0, 10, n), sign * u(rng, 5, 15, n), u(rng, 0, 10, n), u(rng, 0, 8, n)])
        fist_like(rng, n, a, [3, 4])
        thumb_wrapped(rng, n, a)
    elif name == "ball":
        for i in range(1, 5):
            a[:, i] = np.column_stack([u(rng, 30, 55, n), u(rng, -8, 8, n), u(rng, 35, 60, n), u(rng, 20, 45, n)])
        a[:, 0] = np.column_stack([u(rng, 45, 75, n), u(rng, 30, 50, n), u(rng, 15, 35, n), u(rng, 10, 35, n)])
    elif name == "random":
        s = GenerationSettings(independent_frac=0.0, synergy_sd_deg=8.0)
        a, _ = sample_poses(prof, n, rng, s)
    else:
        raise ValueError(name)
    return a


def wrists(rng: np.random.Generator, n: int, prof: HandProfile) -> list[WristPose]:
    """Tilts +-20 deg, distance 280..420 mm, the hand's middle within +-20 mm of the optical axis."""
    out = []
    centre = np.array([0.0, HAND_CENTRE_PER_LENGTH * prof.anthropometry.hand_length_mm, 0.0])
    for _ in range(n):
        rot = tuple(float(x) for x in u(rng, -20, 20, 3))
        c = hand_rotation(rot) @ centre
        off = u(rng, -20, 20, 2)
        out.append(WristPose((float(off[0] - c[0]), float(off[1] - c[1]), float(u(rng, 280, 420, 1)[0])), rot))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="default_right")
    ap.add_argument("--camera", default="webcam_640x480")
    ap.add_argument("--tables", help="table-set directory (default: the profile's; else build one now)")
    ap.add_argument("--poses", type=int, default=40, help="poses per set")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--jitter", type=float, default=0.04, help="sd of the per-segment length/radius jitter")
    ap.add_argument("--noise", type=float, default=3.0, help="sensor noise sd (8-bit levels)")
    ap.add_argument("--repeat", type=int, default=5, help="timing repeats over all frames")
    ap.add_argument("--ik-solver", default="analytic", choices=("analytic", "ccd"))
    ap.add_argument("--pip-from-tf", default="synergy", choices=("synergy", "thesis"))
    ap.add_argument("--sets", default="fist,scissors,ball,random")
    args = ap.parse_args(argv)

    prof = load_hand_profile(args.profile)
    cam = load_camera_profile(args.camera)
    if args.tables:
        tables = load_tables(args.tables, prof)
    else:
        tables = find_tables(prof)
        if tables is None:
            t0 = time.perf_counter()
            tables, rep, _ = build_table_set(prof, cam, GenerationSettings())
            print(f"built tables: {rep.poses} poses in {time.perf_counter() - t0:.1f} s")
            save_tables(tables, Path(tempfile.mkdtemp(prefix="glovedrv-bench-tables-")))
    print(f"tables: {tables.path or '(memory)'}  generated seed {tables.meta.generated.get('seed')} "
          f"poses {tables.meta.generated.get('poses')}")
    rng = np.random.default_rng(args.seed)
    real = jittered(prof, args.jitter, rng)
    scene = SyntheticCamera(real, cam, RenderOptions(noise_sigma=args.noise, seed=args.seed, blur_px=0.6))
    fe = FrontEnd(prof, cam)
    settings = {"policy": "tables", "estimation": {"ik_solver": args.ik_solver, "pip_from_tf": args.pip_from_tf}}
    est = build_pipeline(ComponentContext(prof, cam, settings), collect(get_plugin_manager(load_entrypoints=False)),
                         tables=tables)
    all_feats = []
    print(f"{'set':9} {'hidden MAE':>10} {'all MAE':>8} {'thesis':>7} {'hidden fingers':>15}  sources")
    for name in args.sets.split(","):
        angles = pose_set(name, prof, args.poses, rng)
        wr = wrists(rng, args.poses, prof)
        errs_hidden, errs_all = [], []
        n_hidden, n_total = 0, 0
        sources: Counter[str] = Counter()
        for k in range(args.poses):
            r = scene.render(Pose(angles[k], wr[k], prof.hand), seq=k)
            feats = fe.extract(Frame(r.image, k, 0, "bench"))
            fe.reset()
            if feats.marker is None:
                continue
            all_feats.append(feats)
            est.reset()
            e = est.estimate_features(feats)
            err = np.abs(e.angles_deg - r.angles_deg)
            errs_all.append(err.mean())
            for i, f in enumerate(FINGERS):
                sources[e.fingers[f].source] += 1
                n_total += 1
                if not feats.tip_visible[i]:
                    errs_hidden.append(err[i])
                    n_hidden += 1
        hid = float(np.mean(errs_hidden)) if errs_hidden else float("nan")
        th = THESIS.get(name)
        print(f"{name:9} {hid:10.2f} {float(np.mean(errs_all)):8.2f} {th if th else '-':>7} "
              f"{n_hidden:6d} of {n_total:<6d}  {dict(sources)}")
    times, per_repeat = [], []
    for _ in range(args.repeat):
        rep = []
        for f in all_feats:
            est.reset()
            est.estimate_features(f)  # a first frame (no history), then the timed one with history
            t0 = time.perf_counter()
            est.estimate_features(dataclasses.replace(f, seq=f.seq + 1))
            rep.append((time.perf_counter() - t0) * 1e3)
        times += rep
        per_repeat.append(statistics.median(rep))
    print(f"estimate (after the front end): median {statistics.median(times):.3f} ms per frame (p90 "
          f"{float(np.percentile(times, 90)):.3f}) over {len(times)} frames; per-repeat medians "
          f"{' '.join(f'{m:.3f}' for m in per_repeat)}; thesis 0.9 ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
