#!/usr/bin/env python3
"""Forward-kinematics benchmark: 100,000 poses in one batch (floor: < 100 ms).

Prints medians over repeated runs, for a fresh output array and a reused one,
and the generic matrix-product reference on the same poses as a baseline.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from glovedrv.kinematics import HandGeometry, forward, forward_reference
from glovedrv.profile import load_hand_profile


def median_ms(fn, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1000)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--poses", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args()
    geom = HandGeometry.from_profile(load_hand_profile("default_right"))
    a = np.random.default_rng(0).uniform(0, 90, size=(args.poses, 5, 4))
    out = np.empty((args.poses, 5, 4, 3))
    forward(a, geom, out=out)  # warm-up
    fresh = median_ms(lambda: forward(a, geom), args.repeats)
    reused = median_ms(lambda: forward(a, geom, out=out), args.repeats)
    f32 = median_ms(lambda: forward(a, geom, dtype=np.float32), args.repeats)
    err32 = float(np.abs(forward(a, geom, dtype=np.float32) - forward(a, geom)).max())
    ref = median_ms(lambda: forward_reference(a, geom), max(3, args.repeats // 3))
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
          f"numpy {np.__version__}")
    print(f"FK, {args.poses} poses, median of {args.repeats}:")
    print(f"  fast path, new output array : {fresh:8.1f} ms   (floor 100 ms)")
    print(f"  fast path, reused output    : {reused:8.1f} ms")
    print(f"  fast path, float32          : {f32:8.1f} ms   (max error vs float64 {err32:.1e} mm)")
    print(f"  generic DH matrix product   : {ref:8.1f} ms   (baseline; fast path is {ref / fresh:.1f}x)")


if __name__ == "__main__":
    main()
