"""IK solvers side by side: CCD (docs/method.md) vs the closed form + Newton, error and time (medians).

    python -m glovedrv.bench.ik [--n 2000] [--repeat 5] [--seed 0]

Goals: fingertips of random poses on the grasp synergies (per-finger PIP 0..100, abduction
+-15, MP scattered 8 deg off the synergy -- still reachable, DIP = 2/3 PIP), in each finger's
base frame. Both solvers start from the straight finger. Printed per solver: median and 95th
percentile tip error (mm) and joint error (deg, max over the finger's joints), and the median
time per finger-solve (batched over all goals as in table generation, and one finger at a time
as in the per-frame path). The thumb: damped least squares (3 DoF; numpy and the per-frame plain-Python
version) vs CCD on random thumb goals.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from glovedrv.ik import fingers as ik
from glovedrv.ik.thumb import ThumbModel, thumb_tip_base
from glovedrv.kinematics import HandGeometry
from glovedrv.limits import clamp
from glovedrv.profile.io import load_hand_profile
from glovedrv.synergy import grasp_pose


def timed(fn, repeat):
    out, times = None, []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times)


def report(name, err_mm, err_deg, us_batch, us_single):
    print(f"{name:28} tip err median {np.median(err_mm):7.3f} mm  p95 {np.percentile(err_mm, 95):7.3f} mm   "
          f"joint err median {np.median(err_deg):6.3f} deg p95 {np.percentile(err_deg, 95):6.3f}   "
          f"{us_batch:7.2f} us/finger batched   {us_single:8.1f} us/finger single")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="default_right")
    ap.add_argument("--n", type=int, default=2000, help="poses (x4 long-finger goals)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ccd-iter", type=int, default=100)
    args = ap.parse_args(argv)
    prof = load_hand_profile(args.profile)
    geom = HandGeometry.from_profile(prof)
    model = ik.FingerModel.from_profile(prof, geom)
    rng = np.random.default_rng(args.seed)
    a = grasp_pose(prof, rng.uniform(0, 100, (args.n, 4)), 30.0, abd=rng.uniform(-15, 15, (args.n, 4)))
    a[:, 1:, 0] += rng.normal(0, 8, (args.n, 4))
    a = clamp(a, prof)[:, 1:].reshape(-1, 4)
    idx = np.tile(np.arange(4), args.n)
    goal = ik.finger_tip_base(a, model.lengths[idx])
    m = len(idx)
    print(f"profile {prof.name}: {m} long-finger goals, {args.repeat} repeats, medians")
    (ang, err), t_cf = timed(lambda: ik.solve_analytic(model, idx, goal), args.repeat)
    single = min(200, m)

    def cf_single():
        for j in range(single):
            ik.solve_analytic1(model, int(idx[j]), *goal[j])
    _, t_cf1 = timed(cf_single, args.repeat)
    report("closed form + Newton", err, np.abs(ang - a).max(axis=1), t_cf / m * 1e6, t_cf1 / single * 1e6)
    (ang, err, iters), t_ccd = timed(lambda: ik.solve_ccd(model, idx, goal, max_iter=args.ccd_iter), args.repeat)

    def ccd_single():
        for j in range(single):
            ik.solve_ccd(model, idx[j:j + 1], goal[j:j + 1], max_iter=args.ccd_iter)
    _, t_ccd1 = timed(ccd_single, args.repeat)
    report(f"CCD (<= {args.ccd_iter} iterations)", err, np.abs(ang - a).max(axis=1), t_ccd / m * 1e6,
           t_ccd1 / single * 1e6)
    print(f"{'':28} CCD iterations median {np.median(iters):.0f}, p95 {np.percentile(iters, 95):.0f}")

    tm = ThumbModel(prof, geom)
    nt = min(300, args.n)
    th = grasp_pose(prof, 30.0, rng.uniform(0, 90, nt))[:, 0]
    th[:, 1] = rng.uniform(0, 60, nt)
    goals = thumb_tip_base(th, geom.lengths[0])
    init = np.array([30.0, 20.0, 20.0, 26.7])
    for name, solver in (("thumb damped least squares", tm.solve_newton), ("thumb CCD", tm.solve_ccd)):
        res, t = timed(lambda s=solver: [s(g, init_deg=init) for g in goals], args.repeat)
        err_mm = np.array([r[1] for r in res])
        err_deg = np.array([np.abs(r[0] - th[i]).max() for i, r in enumerate(res)])
        report(name, err_mm, err_deg, float("nan"), t / nt * 1e6)
    return 0


if __name__ == "__main__":
    sys.exit(main())
