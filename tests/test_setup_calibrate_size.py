"""The size step of `glovedrv setup`'s calibration: hand scale and finger lengths from the open flat hand."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.features.frontend import FrontEnd
from glovedrv.kinematics import HandGeometry
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.profile.models import HandProfile
from glovedrv.profile.scale import scaled
from glovedrv.setup.calibrate_hand import calibration_frames, phase_masks
from glovedrv.setup.calibrate_size import MIN_FRAMES, SizeFit, apply_fit, fit_size, step_hand_size

PROF = load_hand_profile("default_right")
CAM = load_camera_profile("webcam_640x480")
LENGTH_FACTORS = {"index": 1.0, "middle": 1.06, "ring": 0.95, "little": 1.0}


def _user(k: float) -> HandProfile:
    """The profile's hand ``k`` times larger, the middle finger 6 % longer and the ring 5 % shorter still."""
    a = PROF.anthropometry
    d = scaled(PROF, a.hand_length_mm * k, a.hand_breadth_mm * k, name="user").model_dump(mode="python")
    for f, m in LENGTH_FACTORS.items():
        d["fingers"][f]["lengths_mm"] = {n: round(v * m, 2) for n, v in d["fingers"][f]["lengths_mm"].items()}
    return HandProfile.model_validate(d)


@pytest.fixture(scope="module")
def capture():
    user = _user(1.1)
    frames = list(calibration_frames(user, CAM, seed=2, fps=10.0))
    return user, frames, phase_masks([f.timestamp_ns for f in frames])[0]


def test_the_open_flat_hand_gives_the_users_size_and_finger_lengths(capture):
    user, frames, op = capture
    fe = FrontEnd(PROF, CAM)
    fit = fit_size([fe.extract(f) for f, o in zip(frames, op, strict=True) if o], PROF, CAM)
    assert fit.frames >= MIN_FRAMES
    assert fit.scale == pytest.approx(1.1, rel=0.025)
    got = HandGeometry.from_profile(apply_fit(PROF, fit)[0]).lengths.sum(axis=1)
    want = HandGeometry.from_profile(user).lengths.sum(axis=1)
    assert np.allclose(got[1:], want[1:], rtol=0.025), (got, want)
    # the fingers' own proportions come through, not only the scale
    rel = got[1:] / got[1]
    assert rel[1] / (want[2] / want[1]) == pytest.approx(1.0, abs=0.015)
    assert rel[2] / (want[3] / want[1]) == pytest.approx(1.0, abs=0.015)


def test_the_profiles_own_hand_is_left_as_it_is():
    frames = list(calibration_frames(PROF, CAM, seed=3, fps=10.0))
    op = phase_masks([f.timestamp_ns for f in frames])[0]
    said: list[str] = []
    out, warnings = step_hand_size(frames, op, PROF, CAM, said.append)
    assert not warnings and out.anthropometry == PROF.anthropometry
    assert np.allclose(HandGeometry.from_profile(out).lengths, HandGeometry.from_profile(PROF).lengths, rtol=0.012)
    assert said and said[-1].startswith("hand size:")


def test_implausible_or_missing_fits_keep_the_geometry():
    nan4 = (float("nan"),) * 4
    for fit, word in ((SizeFit(float("nan"), nan4, 2, float("nan")), "frames"),
                      (SizeFit(1.6, nan4, 40, 0.01), "outside")):
        out, changes, warnings = apply_fit(PROF, fit)
        assert out is PROF and not changes and len(warnings) == 1 and word in warnings[0]
    out, changes, warnings = apply_fit(PROF, SizeFit(1.0, (1.0, 1.3, 1.0, 1.0), 40, 0.01))
    assert "middle" in warnings[0] and out.fingers.middle == PROF.fingers.middle
