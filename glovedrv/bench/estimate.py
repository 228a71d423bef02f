"""Marginal time per frame of ``glovedrv estimate`` (PNG decode included) on frames with hidden fingers.

    python -m glovedrv.bench.estimate [--frames 60] [--repeats 3] [--motion hidden_motion]

Frames of a motion are rendered once to PNG files (synthetic camera, noise 2, blur 0.8); only frames
where the renderer hides at least one fingertip (visible fraction below 0.5) are kept. Then
``glovedrv estimate --json`` runs as a child process, as a user would run it, on the first ``N`` and on
all ``3 N`` of those frames, alternated, ``--repeats`` times each. The marginal time per frame is the
difference of the two runs' times over the ``2 N`` extra frames, so start-up (imports, profile and model
loading, warm-up) drops out: wall time and the child's CPU time (user + system), medians over repeats.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2

HIDDEN_BELOW = 0.5  # a tip with less of its marker visible counts as hidden


def render_hidden_frames(motion_name: str, count: int, out: Path, profile: str,
                         camera: str) -> tuple[list[Path], float]:
    """Write ``count`` PNG frames of ``motion_name`` (looped) with a hidden tip; (files, hidden tips per frame)."""
    from glovedrv.profile.io import load_camera_profile, load_hand_profile
    from glovedrv.render import RenderOptions, SyntheticCamera
    from glovedrv.render.motion import load_motion

    hand, cam = load_hand_profile(profile), load_camera_profile(camera)
    motion = load_motion(motion_name, hand)
    sc = SyntheticCamera(hand, cam, RenderOptions(seed=0, noise_sigma=2.0, blur_px=0.8))
    files: list[Path] = []
    hidden = 0
    seq = 0
    while len(files) < count and seq < 4 * max(count, motion.frame_count):
        r = sc.render(motion.pose_at((seq % motion.frame_count) / motion.fps), seq=seq)
        seq += 1
        n = sum(v < HIDDEN_BELOW for v in r.truth["tip_visible_fraction"].values())
        if n == 0:
            continue
        hidden += n
        path = out / f"frame{len(files):05d}.png"
        cv2.imwrite(str(path), r.image)
        files.append(path)
    if len(files) < count:
        raise SystemExit(f"motion {motion_name!r}: only {len(files)} frames with a hidden tip (asked for {count})")
    return files, hidden / len(files)


def timed_estimate(files: list[Path], profile: str, camera: str, policy: str) -> tuple[float, float]:
    """(wall s, child CPU s) of one ``glovedrv estimate --json`` run over ``files``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "glovedrv", "estimate", "--json", "--profile", profile, "--camera", camera,
                    "--policy", policy, *map(str, files)], check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="N: the short run's frames (the long run has 3 N)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--motion", default="hidden_motion")
    ap.add_argument("--profile", default="default_right")
    ap.add_argument("--camera", default="webcam_640x480")
    ap.add_argument("--policy", default="best")
    args = ap.parse_args(argv)
    if args.frames < 1 or args.repeats < 1:
        ap.error("--frames and --repeats must be at least 1")
    n = args.frames
    with tempfile.TemporaryDirectory(prefix="glovedrv-bench-estimate-") as tmp:
        files, hidden = render_hidden_frames(args.motion, 3 * n, Path(tmp), args.profile, args.camera)
        print(f"{len(files)} PNG frames of {args.motion} with a hidden tip ({hidden:.2f} hidden tips per frame); "
              f"policy {args.policy}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs", flush=True)
        wall, cpu = [], []
        for i in range(args.repeats):
            w1, c1 = timed_estimate(files[:n], args.profile, args.camera, args.policy)
            w3, c3 = timed_estimate(files, args.profile, args.camera, args.policy)
            wall.append((w3 - w1) / (2 * n) * 1e3)
            cpu.append((c3 - c1) / (2 * n) * 1e3)
            print(f"  #{i + 1}: {n} frames {w1:.2f} s, {3 * n} frames {w3:.2f} s -> marginal {wall[-1]:.2f} ms/frame "
                  f"wall, {cpu[-1]:.2f} ms/frame CPU", flush=True)
    print(f"median marginal time per frame: {statistics.median(wall):.2f} ms wall, {statistics.median(cpu):.2f} ms CPU "
          f"(target <= 3 ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
