"""A diagnostic pipeline that echoes a synthetic frame's ground truth (``glovedrv run --pipeline truth``).

It measures the daemon, the transport and the consumers without the estimator:
the sinks get exactly the angles the synthetic camera rendered. Frames without
ground truth (real cameras) give "no hand" estimates. With several hands in the frame
(``truth["hands"]``, synthetic:two_hands), each pipeline echoes its own hand's truth.
"""

from __future__ import annotations

import numpy as np

from glovedrv.joints import FINGERS, angles_from_mapping
from glovedrv.pose import wrist_from_dict
from glovedrv.types import Estimate, FingerState, Frame


class TruthPipeline:
    """``process(frame)`` -> the frame's ``truth`` as an Estimate (source ``truth``)."""

    def __init__(self, hand: str = "right") -> None:
        self.hand = hand

    def process(self, frame: Frame) -> Estimate:
        truth = frame.truth or {}
        truth = truth.get("hands", {}).get(self.hand, truth)
        if "angles_deg" not in truth:
            return Estimate(frame.seq, frame.timestamp_ns, self.hand, np.zeros((5, 4)), None,
                            {f: FingerState(False, "none", 0.0) for f in FINGERS}, hand_present=False)
        angles = np.nan_to_num(angles_from_mapping(truth["angles_deg"]), nan=0.0)
        vis = truth.get("tip_visible_fraction", {})
        fingers = {f: FingerState(float(vis.get(f, 1.0)) > 0.5, "truth", 1.0) for f in FINGERS}
        wrist = wrist_from_dict(truth["wrist"]) if truth.get("wrist") else None
        return Estimate(frame.seq, frame.timestamp_ns, str(truth.get("hand", self.hand)), angles, wrist, fingers,
                        timings_ms={})

    def reset(self) -> None:
        pass

    def close(self) -> None:
        pass
