#!/usr/bin/env python3
"""How much the per-frame pipeline costs when frames come back to back vs after an idle gap.

    python -m glovedrv.bench.gap [--frames 300] [--gap-ms 30] [--repeats 3]

Pre-renders ``--frames`` frames of the synthetic ``demo`` motion (640x480), builds the pipeline
``glovedrv run`` uses (posture trees prebuilt, GC frozen as the daemon does), and times
``EstimationPipeline.process`` per frame (its ``after_frame`` part left out, as the daemon runs it after
sending) in three modes: back to back; after sleeping ``--gap-ms``
(a 30 fps camera's idle time); after busy-waiting the same time. Prints the median / p90 / p99 of
wall time per mode, median over repeats. On the 2-core development VM the same work costs ~1.8x
more after a sleep (docs/daemon.md): this is what separates the daemon's pipeline time from the
front-end and estimation benchmarks' back-to-back figures.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time

import numpy as np

from glovedrv.hookspecs import ComponentContext
from glovedrv.pipeline import build_pipeline
from glovedrv.plugins import collect, get_plugin_manager
from glovedrv.profile.io import load_camera_profile, load_hand_profile


def wait(mode: str, gap_s: float) -> None:
    if mode == "sleep":
        time.sleep(gap_s)
    elif mode == "spin":
        end = time.perf_counter() + gap_s
        while time.perf_counter() < end:
            pass


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--gap-ms", type=float, default=30.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--profile", default="default_right")
    ap.add_argument("--camera", default="webcam_640x480")
    args = ap.parse_args(argv)
    registry = collect(get_plugin_manager())
    ctx = ComponentContext(load_hand_profile(args.profile), load_camera_profile(args.camera),
                           {"loop": True, "realtime": False, "render_process": False})
    src = registry.source("synthetic:demo", ctx)
    src.open()
    frames = [src.read() for _ in range(args.frames)]
    src.close()
    pipe = build_pipeline(ctx, registry)
    pipe.warm_up()
    from glovedrv.pipeline import call_strategies

    call_strategies(pipe.strategies, "prebuild")
    call_strategies(pipe.strategies, "wait_trees")  # the trees a stream builds first, built before timing
    for f in frames[:50]:
        pipe.process(f)
    gc.collect()
    gc.freeze()
    print(f"{args.frames} demo frames, gap {args.gap_ms:g} ms, {args.repeats} repeats; wall ms per frame")
    print(f"  {'mode':14} {'median':>7} {'p90':>7} {'p99':>7}")
    for mode in ("back-to-back", "sleep", "spin"):
        med, p90, p99 = [], [], []
        for _ in range(args.repeats):
            pipe.reset()
            ms = []
            for f in frames:
                wait(mode, args.gap_ms / 1e3)
                t0 = time.perf_counter()
                pipe.process(f, defer_after_frame=True)
                ms.append((time.perf_counter() - t0) * 1e3)
                pipe.after_frame()  # as the daemon: after the datagram, not timed
            med.append(float(np.median(ms)))
            p90.append(float(np.percentile(ms, 90)))
            p99.append(float(np.percentile(ms, 99)))
        print(f"  {mode:14} {statistics.median(med):7.2f} {statistics.median(p90):7.2f} "
              f"{statistics.median(p99):7.2f}")
    gc.unfreeze()
    return 0


if __name__ == "__main__":
    sys.exit(main())
