"""OpenGloves alpha lines: their length over the built-in motions, and the line rate a serial port carries.

    python -m glovedrv.bench.opengloves [--baud 115200] [--seconds 5] [--repeats 3]

Line lengths (characters including the newline) are measured on every frame of
every built-in motion at its fps, mapped with the default right-hand profile, for
each ``driver=`` key set. The line rate is measured by writing estimates as fast
as they come to ``opengloves:/dev/pts/N?baud=B&rate=0`` (a pty with the sink's
serial baud cap switched on) and counting the lines a reader gets, three runs.
"""

from __future__ import annotations

import argparse
import os
import select
import time

import numpy as np

from glovedrv.joints import FINGERS
from glovedrv.profile import load_hand_profile
from glovedrv.render.motion import list_motions, load_motion
from glovedrv.sinks.opengloves import DRIVERS, encode_alpha, limit_arrays, make_og_sink, map_angles
from glovedrv.types import Estimate, FingerState


def line_lengths(driver: str) -> np.ndarray:
    prof = load_hand_profile("default_right")
    lo, hi = limit_arrays(prof.limits_deg)
    out = []
    for name in list_motions():
        m = load_motion(name, prof)
        angles, _, _ = m.sample(np.array(list(m.frame_times())))
        out += [len(encode_alpha(map_angles(a, lo, hi), driver=driver)) for a in angles]
    return np.array(out)


def serial_rate(baud: int, seconds: float) -> float:
    master, slave = os.openpty()
    os.set_blocking(master, False)
    fingers = {f: FingerState(True, "ik", 1.0) for f in FINGERS}
    lo, hi = limit_arrays()
    got = 0
    try:
        with make_og_sink(f"opengloves:{os.ttyname(slave)}?baud={baud}&rate=0", None) as sink:
            t0 = time.monotonic()
            k = 0
            while time.monotonic() - t0 < seconds:
                a = lo + (0.5 + 0.5 * np.sin(k / 10.0)) * (hi - lo)
                sink.send(Estimate(k, time.monotonic_ns(), "right", a, None, fingers))
                k += 1
                while select.select([master], [], [], 0)[0]:
                    got += os.read(master, 65536).count(b"\n")
                time.sleep(0.001)
            elapsed = time.monotonic() - t0
    finally:
        os.close(master)
        os.close(slave)
    return got / elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--baud", type=int, default=115200)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    for d in DRIVERS:
        n = line_lengths(d)
        print(f"driver={d}: {n.size} frames, line length {n.min()}..{n.max()} characters "
              f"(median {np.median(n):.0f}) including the newline")
    rates = [serial_rate(args.baud, args.seconds) for _ in range(args.repeats)]
    print(f"baud={args.baud}: {np.median(rates):.1f} lines/s (median of {args.repeats}: "
          + ", ".join(f"{r:.1f}" for r in rates) + ")")


if __name__ == "__main__":
    main()
