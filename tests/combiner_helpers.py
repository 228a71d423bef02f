"""Shared by the combiner tests: the profile, a still wrist, and a scripted strategy that records its calls."""

from __future__ import annotations

import numpy as np

from glovedrv.estimation.strategy import FingerAnswer
from glovedrv.kinematics import HandGeometry
from glovedrv.pose import WristPose
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.types import MarkerPose

PROF = load_hand_profile("default_right")
CAM = load_camera_profile("webcam_640x480")
GEOM = HandGeometry.from_profile(PROF)
WRIST = WristPose((0.0, 0.0, 350.0), (0.0, 0.0, 0.0))
MARKER = MarkerPose(WRIST.rotation_matrix(), np.array(WRIST.position_mm), np.zeros((4, 2)))
FPS = 30.0


class Scripted:
    """Answers the fingers in ``rows`` (source = its name); records each call as ``calls`` (fingers, the
    answers it was shown) and ``seen`` (fingers, the context's ``never_seen``)."""

    def __init__(self, name, rows=range(5)):
        self.name, self.rows, self.calls, self.seen = name, set(rows), [], []

    def estimate(self, c, fingers):
        self.calls.append((list(fingers), dict(c.answers)))
        self.seen.append((list(fingers), c.never_seen))
        return {r: FingerAnswer(np.zeros(4), self.name, 0.5) for r in fingers if r in self.rows}

    def reset(self):
        pass
