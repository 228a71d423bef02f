"""Front-end accuracy against the synthetic camera's ground truth.

Used by the tests (a small subset) and ``tools/bench_frontend.py --accuracy`` (the full set):

- tip location error (px) of tips that are visible in truth (fraction > ``VISIBLE``) and found;
- visible/hidden classification on tips whose truth fraction is > ``VISIBLE`` or < ``HIDDEN``;
- marker rotation error (deg) and translation error relative to the distance;
- area, hull perimeter and aspect ratio relative to :func:`silhouette_features` of the true
  mask with the true pose.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from glovedrv.features.frontend import FrontEnd
from glovedrv.features.silhouette import silhouette_features
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.types import Features, Frame

VISIBLE = 0.6
HIDDEN = 0.1


@dataclass
class Errors:
    tip_px: list[float] = field(default_factory=list)
    vis_right: list[bool] = field(default_factory=list)
    rot_deg: list[float] = field(default_factory=list)
    trans_rel: list[float] = field(default_factory=list)
    sil_rel: list[tuple[float, float, float]] = field(default_factory=list)  # area, perimeter, aspect
    no_marker: int = 0
    frames: int = 0
    worst: list[tuple[float, str]] = field(default_factory=list)  # (tip error, where) above 2 px

    def summary(self) -> dict[str, Any]:
        t = np.asarray(self.tip_px)
        s = np.abs(np.asarray(self.sil_rel).reshape(-1, 3))

        def stats(a: np.ndarray) -> dict[str, float]:
            if a.size == 0:
                return {"n": 0}
            return {"n": int(a.size), "median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
                    "max": float(a.max())}

        return {
            "frames": self.frames,
            "no_marker": self.no_marker,
            "tip_px": stats(t),
            "visibility_right": float(np.mean(self.vis_right)) if self.vis_right else float("nan"),
            "visibility_n": len(self.vis_right),
            "rot_deg": stats(np.asarray(self.rot_deg)),
            "trans_rel": stats(np.asarray(self.trans_rel)),
            "area_rel": stats(s[:, 0]),
            "perimeter_rel": stats(s[:, 1]),
            "aspect_rel": stats(s[:, 2][np.isfinite(s[:, 2])]),
        }


def compare(features: Features, result: Any, hand: HandProfile, camera: CameraProfile, errors: Errors,
            where: str = "") -> None:
    """Add one frame's errors; ``result`` is a ``glovedrv.render.RenderResult``."""
    errors.frames += 1
    frac = np.asarray(result.tip_visible_fraction, dtype=float)
    for i in range(5):
        if frac[i] > VISIBLE or frac[i] < HIDDEN:
            errors.vis_right.append(bool(features.tip_visible[i]) == bool(frac[i] > VISIBLE))
        if frac[i] > VISIBLE and features.tip_visible[i]:
            e = float(np.hypot(*(features.tips_px[i] - result.tips_px[i])))
            errors.tip_px.append(e)
            if e > 2.0:
                errors.worst.append((e, f"{where} tip {i} frac {frac[i]:.2f}"))
    hp = result.truth["hand_pose"]
    r_true = np.asarray(hp["rotation"], dtype=float)
    t_true = np.asarray(hp["position_mm"], dtype=float)
    m = features.marker
    if m is None:
        errors.no_marker += 1
        return
    d = m.rotation.T @ r_true
    errors.rot_deg.append(float(np.degrees(np.arccos(np.clip((np.trace(d) - 1) / 2, -1, 1)))))
    errors.trans_rel.append(float(np.linalg.norm(m.position_mm - t_true) / np.linalg.norm(t_true)))
    if features.silhouette is None:
        return
    i = camera.intrinsics
    k = result.image.shape[1] / camera.width
    truth = silhouette_features(result.mask, r_true, t_true, hand.markers.aruco.center_mm, i.fx * k, i.fy * k,
                                (i.cx + 0.5) * k - 0.5, (i.cy + 0.5) * k - 0.5)
    s = features.silhouette
    errors.sil_rel.append((s.area_px / truth.area_px - 1, s.hull_perimeter_px / truth.hull_perimeter_px - 1,
                           s.aspect / truth.aspect - 1))


def motion_frames(hand: HandProfile, camera: CameraProfile, motions: Iterable[str], *, step: int = 1,
                  options: Any = None) -> Iterator[tuple[str, int, Any]]:
    """(motion name, seq, RenderResult) for every ``step``-th frame of each motion."""
    from glovedrv.render import RenderOptions, SyntheticCamera
    from glovedrv.render.motion import load_motion

    cam = SyntheticCamera(hand, camera, options or RenderOptions(seed=0, noise_sigma=2.0, blur_px=0.8))
    for name in motions:
        mo = load_motion(name, hand)
        for seq in range(0, mo.frame_count, step):
            yield name, seq, cam.render(mo.pose_at(seq / mo.fps), seq=seq)


def evaluate(hand: HandProfile, camera: CameraProfile, motions: Iterable[str], *, step: int = 1,
             options: Any = None, settings: Any = None) -> Errors:
    """Run a fresh front end over each motion (tracking state kept within a motion)."""
    errors = Errors()
    fe = FrontEnd(hand, camera, settings)
    last = None
    for name, seq, res in motion_frames(hand, camera, motions, step=step, options=options):
        if name != last:
            fe.reset()
            last = name
        f = fe.extract(Frame(res.image, seq, int(seq * 1e9 / 30), source=f"synthetic:{name}"))
        compare(f, res, hand, camera, errors, f"{name}#{seq}")
    return errors
