"""Accuracy and speed of `glovedrv setup` on the synthetic camera, over several seeds (medians and worst cases).

    python tools/bench_setup.py [--seeds 5] [--frames 36]

- colours: learned on one seed's setup frames, scored on unseen frames of another seed (other poses
  with some flexion, wider tilt, gain 0.6-1.4, noise 1-5): per-pixel recall on marker core pixels
  (specular glint excluded, and included), per-pixel precision on the hand (skin, other markers), per-blob
  detection (tip found within 2 px) with the front end;
- hand: segment-length error of the measured hand for the default hand and for an "odd" hand
  (201 x 93 mm, per-finger lengths -10..+7 % off the anthropometric ratios);
- time: the capture + colours + hand steps (no tables) per run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_setup_colors import _test_scenes  # noqa: E402  (the test's scene generator and truth)
from test_setup_hand import odd_hand  # noqa: E402

from glovedrv.features import FrontEnd  # noqa: E402
from glovedrv.features.aruco import camera_matrix  # noqa: E402
from glovedrv.joints import FINGERS  # noqa: E402
from glovedrv.profile.io import load_camera_profile, load_hand_profile  # noqa: E402
from glovedrv.setup.colors import PixelScore, apply_colors, learn_colors  # noqa: E402
from glovedrv.setup.handmeasure import Observation, measure_hand  # noqa: E402
from glovedrv.setup.wizard import detect_markers, synthetic_setup_frames  # noqa: E402
from glovedrv.types import Frame  # noqa: E402


def colour_scores(hand, cam, seed: int, frames: int) -> dict[str, float]:
    import cv2

    fr = list(synthetic_setup_frames(hand, cam, frames, seed=seed))
    rep = learn_colors(((f.image, m) for f, m in zip(fr, detect_markers(fr, hand, cam), strict=True)), hand,
                       camera_matrix(cam))
    ranges = {f: c.hsv_range for f, c in rep.colors.items()}
    if any(r is None for r in ranges.values()):
        return {"recall": 0.0, "recall_all": 0.0, "precision": 0.0, "blob": 0.0}
    score = PixelScore(ranges)
    fe = FrontEnd(apply_colors(hand, ranges), cam)
    ok = tot = 0
    for img, lab, r, clean in _test_scenes(hand, cam, 12, seed=1000 + seed):
        score.add(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), lab, r.mask > 0, clean)
        fe.reset()
        ft = fe.extract(Frame(img, 0, 0))
        for i in range(5):
            if r.tip_visible_fraction[i] >= 0.9:
                tot += 1
                ok += bool(ft.tip_visible[i] and np.hypot(*(ft.tips_px[i] - r.tips_px[i])) < 2.0)
    return {"recall": float(score.recall.min()), "recall_all": float(score.recall_all.min()),
            "precision": float(score.precision.min()), "blob": ok / max(tot, 1)}


def hand_error(true, template, cam, seed: int, frames: int) -> tuple[float, float, float]:
    """(worst segment-length error, worst total-length error over the long fingers, seconds)."""
    t0 = time.perf_counter()
    fr = list(synthetic_setup_frames(true, cam, frames, seed=seed))
    mk = detect_markers(fr, template, cam)
    k = camera_matrix(cam)
    rep = learn_colors(((f.image, m) for f, m in zip(fr, mk, strict=True)), template, k)
    prof = apply_colors(template, {f: c.hsv_range for f, c in rep.colors.items() if c.hsv_range is not None})
    fe = FrontEnd(prof, cam, {"denoise.scale": 1})
    obs = [Observation(ft.marker, ft.tips_px, ft.mask) for ft in map(fe.extract, fr) if ft.marker is not None]
    hm = measure_hand(obs, k, prof)
    secs = time.perf_counter() - t0
    seg, tot = 0.0, 0.0
    for f in FINGERS:
        t = getattr(true.fingers, f).lengths_mm.model_dump()
        m = getattr(hm.profile.fingers, f).lengths_mm.model_dump()
        seg = max(seg, max(abs(m[s] / t[s] - 1) for s in t))
        tot = max(tot, abs(sum(m.values()) / sum(t.values()) - 1))
    return seg, tot, secs


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--frames", type=int, default=36)
    a = ap.parse_args()
    hand = load_hand_profile("default_right")
    cam = load_camera_profile("webcam_640x480")
    cs = [colour_scores(hand, cam, s, 16) for s in range(a.seeds)]
    for key in ("recall", "recall_all", "precision", "blob"):
        v = np.array([c[key] for c in cs])
        print(f"colours {key:<10} (worst finger) median {100 * np.median(v):.2f} %  min {100 * v.min():.2f} %")
    for label, true in (("default", hand), ("odd", odd_hand())):
        r = np.array([hand_error(true, hand, cam, 100 + s, a.frames) for s in range(a.seeds)])
        print(f"hand {label:<7} worst segment error median {100 * np.median(r[:, 0]):.1f} %  max "
              f"{100 * r[:, 0].max():.1f} %;  worst total-length error median {100 * np.median(r[:, 1]):.1f} %  "
              f"max {100 * r[:, 1].max():.1f} %;  {a.frames} frames in {np.median(r[:, 2]):.2f} s (median)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
