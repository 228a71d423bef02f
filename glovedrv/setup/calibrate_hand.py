"""The calibration capture of ``glovedrv setup`` (docs/setup.md, "Calibration capture").

The user performs the built-in ``calibration`` motion (``glovedrv/data/profiles/motions/calibration.yaml``): open
flat hand, fingers spread and swept sideways, each long finger bent slowly on its own and
straightened, a fist held, the hand opened again. Once the profile's geometry, tables and posture
prior exist, the capture is estimated with them and each finger's **0..1 curl range** is set
(:func:`curl_ranges`): the median flexion sum the estimator reports in the open-hand holds is curl 0,
in the fist hold curl 1 (``curl_range`` in the profile; the OSC and OpenGloves mappings read it).

The capture's open-hand holds also fit the hand's size (:mod:`glovedrv.setup.calibrate_size`) and its
fist each long finger's MP vs PIP coupling (:mod:`glovedrv.setup.calibrate_coupling`), before the
tables are built.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from glovedrv.joints import FINGERS
from glovedrv.pose import Pose
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.types import Frame

log = logging.getLogger(__name__)

F64 = npt.NDArray[np.float64]
Progress = Callable[[int], Any]

CALIBRATION_MOTION = "calibration"
# (start, end) seconds of the holds in the calibration motion, used for the curl range
OPEN_HOLDS_S: tuple[tuple[float, float], ...] = ((0.1, 0.9), (16.3, 17.0))
FIST_HOLD_S: tuple[tuple[float, float], ...] = ((14.3, 15.1),)
# what to do from each time on (seconds into the motion), shown to a camera user as the capture runs
CUES_S: tuple[tuple[float, str], ...] = (
    (0.0, "hold the open hand flat"), (1.0, "spread the fingers and sweep them sideways"),
    (3.2, "bend the INDEX finger slowly, then straighten it"), (5.7, "now the MIDDLE finger"),
    (8.2, "now the RING finger"), (10.7, "now the LITTLE finger"), (13.2, "make a FIST and hold it"),
    (15.2, "open the hand and hold it flat"),
)


# ------------------------------------------------------------------ capture


def calibration_frames(hand: HandProfile, camera: CameraProfile, *, seed: int = 0, fps: float | None = None,
                       jitter: Callable[[npt.NDArray[np.uint8], np.random.Generator], npt.NDArray[np.uint8]]
                       | None = None, spans_s: Sequence[tuple[float, float]] | None = None) -> Iterator[Frame]:
    """The calibration motion performed by ``hand`` (its own proportions and couplings) in front of the
    synthetic camera, ``fps`` (default the motion's); ``jitter`` varies each image (lighting, noise);
    ``spans_s``: only the frames inside these (start, end) seconds. Frames carry the renderer's ground
    truth; timestamps follow the motion."""
    from glovedrv.render import RenderOptions, SyntheticCamera
    from glovedrv.render.motion import load_motion

    motion = load_motion(CALIBRATION_MOTION, hand)
    rate = float(fps or motion.fps)
    cam = SyntheticCamera(hand, camera, RenderOptions(seed=seed, background="texture"))
    rng = np.random.default_rng(seed)
    n = int(np.floor(motion.duration_s * rate + 1e-9)) + 1
    for i in range(n):
        t = i / rate
        if spans_s is not None and not any(a <= t <= b for a, b in spans_s):
            continue
        p = motion.pose_at(t)
        res = cam.render(Pose(p.angles_deg, p.wrist, hand.hand), seq=i)
        img = res.image if jitter is None else jitter(res.image, rng)
        yield Frame(img, i, round(t * 1e9), "synthetic:calibration", truth=dict(res.truth), name=f"calib_{i:04d}")


def _in_spans(timestamps_ns: Sequence[int], spans: Sequence[tuple[float, float]]) -> npt.NDArray[np.bool_]:
    t = (np.asarray(timestamps_ns, dtype=float) - float(timestamps_ns[0])) / 1e9 if len(timestamps_ns) else np.zeros(0)
    out = np.zeros(len(t), bool)
    for a, b in spans:
        out |= (t >= a) & (t <= b)
    return out


def phase_masks(timestamps_ns: Sequence[int]) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """(open, fist) boolean masks of the frames inside the motion's open-hand and fist holds."""
    return _in_spans(timestamps_ns, OPEN_HOLDS_S), _in_spans(timestamps_ns, FIST_HOLD_S)


# ------------------------------------------------------------------ curl range


def flexion_sums_deg(angles_deg: npt.ArrayLike) -> F64:
    """(..., 5) per finger flexion sums: thumb CM palmar + MP + IP, long fingers MP + PIP + DIP (degrees)."""
    a = np.asarray(angles_deg, dtype=float)
    out = np.empty(a.shape[:-2] + (5,))
    out[..., 0] = a[..., 0, 0] + a[..., 0, 2] + a[..., 0, 3]
    out[..., 1:] = a[..., 1:, 0] + a[..., 1:, 2] + a[..., 1:, 3]
    return out


def curl_ranges(angles_deg: npt.ArrayLike, open_mask: npt.ArrayLike, fist_mask: npt.ArrayLike,
                ) -> tuple[dict[str, dict[str, float]], list[str]]:
    """Per finger ``{open_deg, fist_deg}``: medians of the estimated flexion sums over the open-hand and fist
    frames (``angles_deg`` (N, 5, 4)); a finger whose fist is not at least 10 deg past its open hand is
    left out, with a warning."""
    from glovedrv.profile.models import CURL_SPAN_MIN_DEG

    sums = flexion_sums_deg(angles_deg)
    op, fi = np.asarray(open_mask, bool), np.asarray(fist_mask, bool)
    if not op.any() or not fi.any():
        return {}, ["curl range: the capture has no open-hand or no fist frames; kept the joint-limit ranges"]
    out: dict[str, dict[str, float]] = {}
    warnings = []
    for i, f in enumerate(FINGERS):
        lo = float(np.nanmedian(sums[op, i]))
        hi = float(np.nanmedian(sums[fi, i]))
        if not (np.isfinite(lo) and np.isfinite(hi)) or hi < lo + CURL_SPAN_MIN_DEG:
            warnings.append(f"curl range: {f} flexes only {hi - lo:.0f} deg from open hand to fist; kept the "
                            "joint-limit range")
            continue
        out[f] = {"open_deg": round(lo, 1), "fist_deg": round(hi, 1)}
    return out, warnings
