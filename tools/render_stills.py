#!/usr/bin/env python3
"""Render unrelated held-out stills with ground truth: the per-frame accuracy check of the product path.

    python tools/render_stills.py DIR [--seed 21] [--per-set 30] [--profile default_right]
    glovedrv estimate --profile default_right DIR --json > est.jsonl
    python tools/score.py est.jsonl DIR/truth.jsonl --by set

The pose sets of tools/bench_estimation.py (fist, scissors, ball, random grasp; ``--per-set`` each),
shuffled into one folder, rendered with a hand whose every segment length and radius is jittered by
4 % (sd) from the profile, sensor noise sigma 3 and blur 0.6 px, at the bench's random wrists. Frames
are DIR/000000.png ...; DIR/truth.jsonl has one truth object per frame (docs/conventions.md) plus ``set``.
`glovedrv estimate` detects that consecutive stills cannot follow each other (docs/temporal.md,
"Cuts") and estimates each on its own.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from glovedrv.bench import estimation as bench  # noqa: E402
from glovedrv.pose import Pose  # noqa: E402
from glovedrv.profile.io import load_camera_profile, load_hand_profile  # noqa: E402
from glovedrv.render import RenderOptions, SyntheticCamera  # noqa: E402

SETS = ("fist", "scissors", "ball", "random")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="folder for the frames and truth.jsonl")
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--per-set", type=int, default=30)
    ap.add_argument("--profile", default="default_right")
    ap.add_argument("--camera", default="webcam_640x480")
    args = ap.parse_args(argv)
    if args.per_set < 1:
        ap.error("--per-set must be >= 1")
    prof, cam = load_hand_profile(args.profile), load_camera_profile(args.camera)
    rng = np.random.default_rng(args.seed)
    real = bench.jittered(prof, 0.04, rng)
    scene = SyntheticCamera(real, cam, RenderOptions(noise_sigma=3, seed=args.seed, blur_px=0.6))
    items = []
    for name in SETS:
        angles, wrists = bench.pose_set(name, prof, args.per_set, rng), bench.wrists(rng, args.per_set, prof)
        items += [(name, angles[k], wrists[k]) for k in range(args.per_set)]
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "truth.jsonl").open("w", encoding="utf-8") as fh:
        for seq, i in enumerate(rng.permutation(len(items))):
            name, angles, wrist = items[i]
            r = scene.render(Pose(angles, wrist, prof.hand), seq=seq)
            cv2.imwrite(str(args.out / f"{seq:06d}.png"), r.image)
            fh.write(json.dumps({**r.truth, "seq": seq, "frame": f"{seq:06d}.png", "set": name}) + "\n")
    print(f"wrote {len(items)} stills ({', '.join(SETS)}; {args.per_set} each) to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
