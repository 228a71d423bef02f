#!/usr/bin/env python3
"""Front-end benchmark: per-stage speed on 640x480 frames, and accuracy against renderer truth.

    python -m glovedrv.bench.frontend                 # speed: one thread and default threads
    python -m glovedrv.bench.frontend --accuracy      # accuracy over every built-in motion
    python -m glovedrv.bench.frontend --accuracy --step 1 --background texture

Speed: frames are rendered once (synthetic camera, noise 2, blur 0.8, textured background,
all built-in motions), then the front end runs over them in order (tracking as in use) --
``--repeat`` passes; medians and p99 of each stage over all frames. The thesis's figure for
the same work (noise removal 23.6 ms + fingertip location 4.8 ms, Pentium E5200) is printed
beside ours.
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np

from glovedrv.features.evaluate import HIDDEN, VISIBLE, evaluate, motion_frames
from glovedrv.features.frontend import FrontEnd
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.types import Frame

THESIS_MS = 28.4  # the thesis per frame: noise removal 23.6 + fingertip location 4.8 (docs/method.md)
STAGES = ("denoise", "marker", "tips", "silhouette", "total")


def speed(args: argparse.Namespace) -> None:
    from glovedrv.render import RenderOptions
    from glovedrv.render.motion import list_motions

    hand, cam = load_hand_profile(args.profile), load_camera_profile(args.camera)
    opts = RenderOptions(seed=0, noise_sigma=2.0, blur_px=0.8, background=args.background)
    t0 = time.perf_counter()
    frames = [(name, seq, r.image) for name, seq, r in motion_frames(hand, cam, list_motions(in_view=True),
                                                                    step=args.step, options=opts)][: args.frames]
    print(f"{len(frames)} frames {cam.width}x{cam.height} rendered in {time.perf_counter() - t0:.1f} s "
          f"(background {args.background}, noise 2, blur 0.8); load average {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} CPUs")
    default_threads = cv2.getNumThreads()
    for threads in (1, default_threads):
        cv2.setNumThreads(threads)
        fe = FrontEnd(hand, cam)
        times: dict[str, list[float]] = {k: [] for k in STAGES}
        cpu: list[float] = []
        roi_share: list[float] = []  # per frame: share of the frame processed (1 = whole, untracked)
        for _ in range(args.repeat):
            last = None
            for name, seq, image in frames:
                if name != last:
                    fe.reset()
                    last = name
                c0 = time.thread_time_ns()
                f = fe.extract(Frame(image, seq, 0))
                cpu.append((time.thread_time_ns() - c0) / 1e6)
                roi = getattr(fe, "last_roi", None)
                h2, w2 = f.mask.shape if f.mask is not None else (1, 1)
                roi_share.append(1.0 if roi is None else (roi[2] - roi[0]) * (roi[3] - roi[1]) / (w2 * h2))
                for k in STAGES:
                    times[k].append(f.timings_ms[k])
        print(f"\ncv2 threads = {threads}" + (" (default)" if threads == default_threads else ""))
        print(f"  {'stage':<11} {'median ms':>10} {'p99 ms':>9}")
        for k in STAGES:
            a = np.asarray(times[k])
            print(f"  {k:<11} {np.median(a):>10.3f} {np.percentile(a, 99):>9.3f}")
        if threads == 1:  # CPU time of this thread: what the work costs, whatever else runs on the machine
            print(f"  {'total cpu':<11} {np.median(cpu):>10.3f} {np.percentile(cpu, 99):>9.3f}  (thread CPU time)")
            r = np.asarray(roi_share)
            print(f"  tracking: {100 * np.mean(r < 1):.0f} % of frames in an ROI, median ROI "
                  f"{100 * np.median(r):.0f} % of the frame; {getattr(fe, 'roi_fallbacks', 0)} redone whole "
                  "(hand reached the ROI's edge)")
        med = float(np.median(times["total"]))
        print(f"  whole front end {med:.2f} ms median = {THESIS_MS / med:.1f}x faster than the thesis's "
              f"{THESIS_MS} ms (noise removal + fingertip location; marker pose was another 0.9 ms)")
    cv2.setNumThreads(default_threads)


def accuracy(args: argparse.Namespace) -> None:
    from glovedrv.render import RenderOptions
    from glovedrv.render.motion import list_motions

    hand, cam = load_hand_profile(args.profile), load_camera_profile(args.camera)
    motions = args.motion or list_motions(in_view=True)
    for bg in (["plain", "texture"] if args.background == "both" else [args.background]):
        t0 = time.perf_counter()
        e = evaluate(hand, cam, motions, step=args.step,
                     options=RenderOptions(seed=0, noise_sigma=2.0, blur_px=0.8, background=bg))
        s = e.summary()
        print(f"\n{s['frames']} frames, background {bg}, motions {', '.join(motions)} "
              f"({time.perf_counter() - t0:.1f} s); marker missed on {s['no_marker']}")

        def line(label: str, st: dict, scale: float, unit: str, goal: str) -> None:
            if not st.get("n"):
                print(f"  {label:<34} (none)")
                return
            print(f"  {label:<34} median {st['median'] * scale:7.3f}  p95 {st['p95'] * scale:7.3f}  "
                  f"max {st['max'] * scale:7.3f} {unit:<4} (goal {goal}; n={st['n']})")

        line("tip location (visible tips)", s["tip_px"], 1, "px", "median <= 1.0, max <= 3")
        print(f"  {'tip visible/hidden right':<34} {100 * s['visibility_right']:.2f} % of {s['visibility_n']} "
              f"tips with truth fraction > {VISIBLE} or < {HIDDEN} (goal >= 99 %)")
        line("marker rotation", s["rot_deg"], 1, "deg", "median <= 1")
        line("marker translation / distance", s["trans_rel"], 100, "%", "median <= 1 %")
        line("area vs true mask", s["area_rel"], 100, "%", "<= 2 %")
        line("hull perimeter vs true mask", s["perimeter_rel"], 100, "%", "<= 2 %")
        line("aspect ratio vs true mask", s["aspect_rel"], 100, "%", "<= 2 %")
        if args.verbose:
            for err, where in sorted(e.worst)[-10:]:
                print(f"    tip error {err:.2f} px at {where}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--accuracy", action="store_true", help="accuracy against renderer truth instead of speed")
    p.add_argument("--profile", default="default_right")
    p.add_argument("--camera", default="webcam_640x480")
    p.add_argument("--background", default=None, choices=["plain", "texture", "both"])
    p.add_argument("--step", type=int, default=None, help="use every STEP-th frame of each motion")
    p.add_argument("--motion", action="append", help="motion name (repeatable; default: all built-ins)")
    p.add_argument("--frames", type=int, default=400, help="speed: at most this many distinct frames")
    p.add_argument("--repeat", type=int, default=2, help="speed: passes over the frames")
    p.add_argument("-v", "--verbose", action="store_true")
    args = p.parse_args()
    if args.accuracy:
        args.background = args.background or "both"
        args.step = args.step or 2
        accuracy(args)
    else:
        args.background = args.background if args.background in ("plain", "texture") else "texture"
        args.step = args.step or 3
        speed(args)


if __name__ == "__main__":
    main()
