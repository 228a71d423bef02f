"""Marginal time per frame of ``glovedrv estimate`` (PNG decode included) on frames with hidden fingers.

    python -m glovedrv.bench.estimate [--frames 120] [--repeats 3] [--motion hidden_motion]

Frames of a motion are rendered once to PNG files (synthetic camera, noise 2, blur 0.8); only frames
where the renderer hides at least one fingertip (visible fraction below 0.5) are kept. Then
``glovedrv estimate --json`` runs on them as a child process, as a user would run it, with its output
unbuffered; each JSON line is timed as it arrives. After the first ``--skip`` lines (start-up and the
first frames' one-off work), the marginal time per frame is the median interval between lines (wall
time, p90 beside it) and the child's CPU time (user + system, from /proc) over those frames divided by
their number. Medians over ``--repeats`` runs.

``--stages``: instead, the same frames through the same pipeline in this process (decoded beforehand, so
no decode), and where the pipeline thread's CPU time goes per frame: the front end's stages (its own
timings), each occlusion strategy the combiner asked, the rest of the estimate step and the JSON line.
Per frame the least over ``--repeats`` passes (the least disturbed by other processes), then the mean
over the frames after ``--skip``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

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


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def timed_estimate(files: list[Path], profile: str, camera: str, policy: str,
                   skip: int) -> tuple[list[float], float, float]:
    """One ``glovedrv estimate --json`` run over ``files``: (intervals between output lines after the first
    ``skip`` (s), wall s and CPU s from line ``skip`` to the last)."""
    cmd = [sys.executable, "-u", "-m", "glovedrv", "estimate", "--json", "--profile", profile, "--camera", camera,
           "--policy", policy, *map(str, files)]
    arrivals: list[tuple[float, float]] = []
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL) as child:
        assert child.stdout is not None
        for n, _line in enumerate(child.stdout, 1):
            cpu = _cpu_s(child.pid) if n == skip or n == len(files) else float("nan")
            arrivals.append((time.perf_counter(), cpu))
        if child.wait() != 0 or len(arrivals) != len(files):
            raise SystemExit(f"glovedrv estimate failed (exit {child.returncode}, "
                             f"{len(arrivals)} of {len(files)} lines)")
    t = [a[0] for a in arrivals]
    gaps = [b - a for a, b in zip(t[skip - 1:], t[skip:], strict=False)]
    return gaps, t[-1] - t[skip - 1], arrivals[-1][1] - arrivals[skip - 1][1]


class _Timed:
    """Wraps ``inner``: calls of its method ``method`` add their thread CPU time to ``spent[name]`` (ms)."""

    def __init__(self, inner: Any, method: str, name: str, spent: dict[str, float]) -> None:
        self._inner, self._name, self._spent = inner, name, spent
        self._call = getattr(inner, method)
        setattr(self, method, self._timed)

    def _timed(self, *args: Any, **kwargs: Any) -> Any:
        t = time.thread_time()
        try:
            return self._call(*args, **kwargs)
        finally:
            self._spent[self._name] += (time.thread_time() - t) * 1e3

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def stage_times(files: list[Path], profile: str, camera: str, policy: str, skip: int,
                repeats: int) -> dict[str, float]:
    """Thread CPU ms per frame by stage of ``glovedrv estimate``'s pipeline on ``files`` (see ``--stages``)."""
    from glovedrv.capture.images import read_image
    from glovedrv.cli.cmd_run import load_profiles
    from glovedrv.hookspecs import ComponentContext
    from glovedrv.pipeline import build_pipeline
    from glovedrv.plugins import collect, get_plugin_manager
    from glovedrv.settings import Settings
    from glovedrv.types import Frame

    hand, cam = load_profiles(profile, camera)
    pipe = build_pipeline(ComponentContext(hand, cam, Settings(policy=policy)), collect(get_plugin_manager()))
    pipe.warm_up()
    spent: dict[str, float] = defaultdict(float)
    pipe.strategies = {n: _Timed(s, "estimate", f"strategy {n}", spent)  # type: ignore[misc]
                       for n, s in pipe.strategies.items()}
    pipe.extractor = _Timed(pipe.extractor, "extract", "front end", spent)  # type: ignore[assignment]
    pipe.output = _Timed(pipe.output, "process", "output stage", spent)  # type: ignore[assignment]
    images = [read_image(p, (cam.width, cam.height)) for p in files]
    best: list[dict[str, float]] = [{} for _ in images]
    try:
        for _ in range(repeats + 1):  # the first pass builds what the frames need once (k-d trees): not counted
            pipe.reset()
            for seq, image in enumerate(images):
                spent.clear()
                t0 = time.thread_time()
                est = pipe.process(Frame(image=image, seq=seq, timestamp_ns=int(round(seq / cam.fps * 1e9)),
                                         source="images"), defer_after_frame=True)
                t1 = time.thread_time()
                json.dumps(est.to_json_dict(), separators=(",", ":"))
                t2 = time.thread_time()
                got = dict(spent)
                got.update({f"  front end {k} (wall)": v for k, v in est.timings_ms.items()
                            if k in ("denoise", "marker", "tips", "silhouette")})
                got["json line"] = (t2 - t1) * 1e3
                got["total"] = (t2 - t0) * 1e3
                got["the rest (combiner, cuts, clamp)"] = got["total"] - sum(spent.values()) - got["json line"]
                for k, v in got.items():
                    best[seq][k] = min(v, best[seq].get(k, float("inf")))
    finally:
        pipe.close()
    kept = best[skip:]
    return {k: sum(b.get(k, 0.0) for b in kept) / len(kept) for k in {k for b in kept for k in b}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120, help="frames with a hidden tip to estimate per run")
    ap.add_argument("--skip", type=int, default=10, help="output lines left out at the start")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--motion", default="hidden_motion")
    ap.add_argument("--profile", default="default_right")
    ap.add_argument("--camera", default="webcam_640x480")
    ap.add_argument("--policy", default="best")
    ap.add_argument("--stages", action="store_true",
                    help="where the pipeline's CPU time goes per frame, in this process (no decode)")
    args = ap.parse_args(argv)
    if args.repeats < 1 or not 1 <= args.skip < args.frames - 1:
        ap.error("--repeats must be at least 1 and --skip between 1 and --frames - 2")
    with tempfile.TemporaryDirectory(prefix="glovedrv-bench-estimate-") as tmp:
        files, hidden = render_hidden_frames(args.motion, args.frames, Path(tmp), args.profile, args.camera)
        print(f"{len(files)} PNG frames of {args.motion} with a hidden tip ({hidden:.2f} hidden tips per frame); "
              f"policy {args.policy}; first {args.skip} left out; load average {os.getloadavg()[0]:.2f} "
              f"on {os.cpu_count()} CPUs", flush=True)
        if args.stages:
            got = stage_times(files, args.profile, args.camera, args.policy, args.skip, args.repeats)
            print(f"pipeline thread CPU per frame (ms; per frame the least of {args.repeats} passes, mean over "
                  "frames):")
            front = [k for k in got if k.startswith("  front end")]
            rest = sorted((k for k in got if k not in front and k not in ("total", "front end")),
                          key=lambda k: -got[k])
            for k in ("total", "front end", *front, *rest):
                print(f"  {k:36s} {got[k]:7.3f}")
            return 0
        p50, p90, cpu = [], [], []
        for i in range(args.repeats):
            gaps, wall, cpu_s = timed_estimate(files, args.profile, args.camera, args.policy, args.skip)
            n = len(gaps)
            p50.append(statistics.median(gaps) * 1e3)
            p90.append(sorted(gaps)[int(0.9 * (n - 1))] * 1e3)
            cpu.append(cpu_s / n * 1e3)
            print(f"  #{i + 1}: {n} frames in {wall:.2f} s: {wall / n * 1e3:.2f} ms/frame wall (median "
                  f"{p50[-1]:.2f}, p90 {p90[-1]:.2f}), {cpu[-1]:.2f} ms/frame CPU", flush=True)
    print(f"median marginal time per frame: {statistics.median(p50):.2f} ms wall (p90 {statistics.median(p90):.2f}), "
          f"{statistics.median(cpu):.2f} ms CPU (target <= 3 ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
