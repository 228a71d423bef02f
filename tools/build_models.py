#!/usr/bin/env python3
"""Rebuild the posture models that ship for the built-in profiles (glovedrv/data/posture/<profile>/).

    python tools/build_models.py                       # every built-in hand profile
    python tools/build_models.py --profile default_right

Run it when tests/test_shipped_models.py says a shipped model's fingerprint does not match the code (the
renderer, the silhouette features, the posture library or a built-in profile changed). About 30 s of CPU per
profile; the models are built exactly as on a user's first run, then stored compactly (docs/performance.md).
"""

from __future__ import annotations

import argparse
import sys
import time

from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.temporal.posture_model import build_posture_model
from glovedrv.temporal.posture_shipped import save_shipped, shipped_dir

BUILT_IN = ("default_right", "default_left")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", action="append", help="built-in hand profile (repeatable; default: all)")
    ap.add_argument("--camera", default="webcam_640x480")
    args = ap.parse_args(argv)
    cam = load_camera_profile(args.camera)
    for name in args.profile or BUILT_IN:
        prof = load_hand_profile(name)
        t0 = time.perf_counter()
        model = build_posture_model(prof, cam)
        out = save_shipped(model, prof, shipped_dir() / name)
        size = sum(p.stat().st_size for p in out.iterdir())
        print(f"{name}: {model.angles_deg.shape[0]} postures in {time.perf_counter() - t0:.0f} s -> {out} "
              f"({size / 2 ** 20:.1f} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
