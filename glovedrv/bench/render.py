#!/usr/bin/env python3
"""Synthetic-camera benchmark: prints medians over repeated runs, one core.

- full 640x480 frames per second (floor 250), clean and with sensor effects;
- silhouette-only renders per second at 320x240 (floor 3,000) and 160x120,
  one call per pose (``render_silhouette``) and batched (``render_silhouettes``).

Poses are sampled along the built-in ``demo`` motion (open hand, fist, scissors,
ball, thumb curl, wrist tilts), so every kind of occlusion is in the mix. Each
figure is the median over ``--repeats`` runs of ``--frames`` renders; both the
process CPU time (what one core delivers, fairly robust on a shared machine)
and the wall-clock time are shown, plus the best run's CPU rate (closest to an
idle machine).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from glovedrv.pose import Pose, WristPose  # noqa: E402
from glovedrv.profile import load_camera_profile, load_hand_profile  # noqa: E402
from glovedrv.render import RenderOptions, SyntheticCamera  # noqa: E402
from glovedrv.render.motion import load_motion  # noqa: E402


def medians(fn: Callable[[], None], count: int, repeats: int) -> tuple[float, float, float]:
    """(median CPU, median wall, best CPU) items per second of ``fn`` (which does ``count`` items)."""
    fn()  # warm-up
    cpu, wall = [], []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return count / float(np.median(cpu)), count / float(np.median(wall)), count / float(np.min(cpu))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200, help="renders per run (default 200)")
    ap.add_argument("--repeats", type=int, default=7, help="runs per figure (default 7)")
    ap.add_argument("--batch", type=int, default=256, help="poses per render_silhouettes call (default 256)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    hand, camera = load_hand_profile("default_right"), load_camera_profile("webcam_640x480")
    motion = load_motion("demo", hand)
    ts = np.linspace(0, motion.duration_s, args.frames, endpoint=False)
    poses = [motion.pose_at(t) for t in ts]
    angles = np.stack([p.angles_deg for p in poses])
    wrists: list[WristPose] = [p.wrist for p in poses]

    print(f"glovedrv render benchmark  python {platform.python_version()}  numpy {np.__version__}  "
          f"opencv {cv2.__version__}  {platform.machine()}  cv2 threads {cv2.getNumThreads()}")
    print(f"{args.frames} poses along the demo motion, median of {args.repeats} runs\n")
    print(f"{'what':56s} {'median/s CPU':>12s} {'median/s wall':>13s} {'best/s CPU':>10s}  floor")

    def row(label: str, fn: Callable[[], None], count: int, floor: str = "") -> None:
        c, w, b = medians(fn, count, args.repeats)
        print(f"{label:56s} {c:12.0f} {w:13.0f} {b:10.0f}  {floor}")

    for label, opts, floor in (
        ("full frame 640x480, plain background", RenderOptions(), "250"),
        ("full frame 640x480, texture + noise 3 + blur 0.8", RenderOptions(background="texture", noise_sigma=3.0,
                                                                         blur_px=0.8), ""),
    ):
        cam = SyntheticCamera(hand, camera, opts)

        def full(cam: SyntheticCamera = cam) -> None:
            for i, p in enumerate(poses):
                cam.render(p, i)

        row(label, full, len(poses), floor)

    cam = SyntheticCamera(hand, camera)
    for size, floor in (((320, 240), "3000"), ((160, 120), "")):
        def single(size: tuple[int, int] = size) -> None:
            for a, w in zip(angles, wrists, strict=True):
                cam.render_silhouette(a, w, size)

        reps = max(1, args.batch // len(poses)) if len(poses) < args.batch else 1
        big_a = np.concatenate([angles] * reps) if reps > 1 else angles
        big_w = wrists * reps
        out = np.empty((len(big_a), size[1], size[0]), np.uint8)

        def batched(size: tuple[int, int] = size, big_a: np.ndarray = big_a, big_w: list[WristPose] = big_w,
                    out: np.ndarray = out) -> None:
            for s in range(0, len(big_a), args.batch):
                e = min(s + args.batch, len(big_a))
                cam.render_silhouettes(big_a[s:e], big_w[s:e], size, out=out[s:e])

        row(f"silhouette {size[0]}x{size[1]}, one call per pose", single, len(poses), floor)
        row(f"silhouette {size[0]}x{size[1]}, batches of {args.batch}", batched, len(big_a), floor)

    one = Pose(angles[0], wrists[0])
    c, w, _ = medians(lambda: cam.render(one), 1, 30)
    print(f"\nsingle full frame latency (median): {1000 / c:.2f} ms CPU, {1000 / w:.2f} ms wall")
    print(f"load average while measuring: {', '.join(f'{x:.2f}' for x in os.getloadavg())} "
          f"(CPU time is inflated too when other processes share the cores)")


if __name__ == "__main__":
    main()
