"""The online hand size on the generalisation bench's hands: does it reach the truth, how fast, per finger.

    python -m glovedrv.bench.calibration_size                      # development seeds 101-104
    python -m glovedrv.bench.calibration_size --seeds report --categories off10 --poses fist

Per sequence of :mod:`glovedrv.bench.generalise` (the same hands, motions and cached front-end features),
:class:`glovedrv.estimation.handsize.HandSize` reads every frame as ``glovedrv estimate`` would. Printed:
the drawn hand's scale against the profile (hand length ratio) and each long finger's length ratio; the
frame at which the estimate first leaves 1; the estimate after 5 and 15 frames and at the end; the scale
applied at the end (1 inside the dead band); each long finger's envelope at the end. The last lines give,
per category, the median and the largest absolute error of the final estimate, and the median frame of
the first estimate.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

from glovedrv.bench.generalise import CACHE, DEV_SEEDS, POSES, REPORT_SEEDS, render_sequence, seed_hand
from glovedrv.estimation.handsize import HandSize
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.types import Features

CATEGORIES = ("off10", "individual", "tips_out")
PROFILE, CAMERA = "default_right", "webcam_640x480"  # the generalisation bench's defaults
LONG = ("index", "middle", "ring", "little")


@dataclass(frozen=True)
class SizeTrack:
    """How the online size followed one sequence."""

    estimates: tuple[float, ...]  # per frame, the estimate after that frame
    first_frame: int | None  # the first frame whose estimate is not 1 (None: never)
    applied: float  # the scale applied after the last frame
    envelopes: tuple[float, float, float, float]  # index..little at the end (NaN: never read)

    def at(self, frame: int) -> float:
        return self.estimates[min(frame, len(self.estimates) - 1)]


def track(features: list[Features], prof: HandProfile, cam: CameraProfile) -> SizeTrack:
    """Run the online hand size over ``features`` from a fresh start."""
    hs = HandSize(prof, cam)
    est = []
    for f in features:
        hs.observe(f)
        est.append(hs.estimate)
    first = next((i for i, v in enumerate(est) if v != 1.0), None)
    return SizeTrack(tuple(est), first, hs.scale, hs.finger_envelopes[1:])  # type: ignore[arg-type]


def finger_ratios(hand: HandProfile, prof: HandProfile) -> list[float]:
    """Each long finger's total length in ``hand`` over the profile's."""
    def total(p: HandProfile, f: str) -> float:
        return float(sum(getattr(p.fingers, f).lengths_mm.model_dump().values()))

    return [total(hand, f) / total(prof, f) for f in LONG]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--categories", default=",".join(CATEGORIES))
    ap.add_argument("--poses", default=",".join(POSES))
    ap.add_argument("--seeds", default="dev", help="'dev' (default), 'report' or a comma list")
    ap.add_argument("--cache", default=str(CACHE), help="the generalisation bench's feature cache")
    args = ap.parse_args(argv)
    seeds = {"report": REPORT_SEEDS, "dev": DEV_SEEDS}.get(args.seeds) or tuple(int(s) for s in args.seeds.split(","))
    prof = load_hand_profile(PROFILE)
    cam = load_camera_profile(CAMERA)
    print("online hand size: truth = drawn hand length / profile's (fingers: each long finger's length ratio); "
          "est@N = estimate after N frames; first = frame of the first estimate; env = each finger's envelope")
    for c in [c for c in args.categories.split(",") if c]:
        errs, firsts = [], []
        for pz in [p for p in args.poses.split(",") if p]:
            for s in seeds:
                hand = seed_hand(prof, c, s)
                truth = hand.anthropometry.hand_length_mm / prof.anthropometry.hand_length_mm
                t = track(render_sequence(c, pz, s, prof, cam, Path(args.cache)).features, prof, cam)
                errs.append(abs(t.at(10**9) / truth - 1.0))
                if t.first_frame is not None:
                    firsts.append(t.first_frame)
                fr = " ".join(f"{x:.3f}" for x in finger_ratios(hand, prof))
                env = " ".join("-" if math.isnan(x) else f"{x:.3f}" for x in t.envelopes)
                print(f"{c:<10} {pz:<8} s{s}  truth {truth:.3f} (fingers {fr})  first {t.first_frame}  "
                      f"est@5 {t.at(5):.3f} est@15 {t.at(15):.3f} end {t.at(10**9):.3f} applied {t.applied:.3f}  "
                      f"env {env}", flush=True)
        if errs:
            print(f"{c}: final estimate off the truth by median {100 * statistics.median(errs):.1f} %, at most "
                  f"{100 * max(errs):.1f} %; first estimate at frame "
                  f"{statistics.median(firsts) if firsts else float('nan'):g} (median)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
