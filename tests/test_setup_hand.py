"""Setup step 3: finger lengths measured from a rendered open hand (not the default's proportions) within 5 %."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.features import FrontEnd
from glovedrv.features.aruco import camera_matrix
from glovedrv.joints import FINGERS
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.profile.models import HandProfile
from glovedrv.profile.scale import anthropometric_profile
from glovedrv.setup.colors import apply_colors, learn_colors
from glovedrv.setup.handmeasure import Observation, fit_circle, intersect_lines, measure_hand
from glovedrv.setup.wizard import detect_markers, synthetic_setup_frames

FINGER_SCALE = {"thumb": 0.94, "index": 1.07, "middle": 1.0, "ring": 1.05, "little": 0.9}


def odd_hand() -> HandProfile:
    """A hand unlike the default: longer and broader (length 201, breadth 93 mm, so a different
    length/breadth ratio) and per-finger lengths off the anthropometric ratios by -10..+7 %."""
    base = anthropometric_profile(201.0, 93.0, name="odd")
    d = base.model_dump(mode="python")
    for f, k in FINGER_SCALE.items():
        d["fingers"][f]["lengths_mm"] = {n: round(v * k, 2) for n, v in d["fingers"][f]["lengths_mm"].items()}
    return HandProfile.model_validate(d)


@pytest.fixture(scope="module")
def observed():
    """The odd hand's setup frames through the front end: (true hand, template, observations, K, profile)."""
    true = odd_hand()
    template = load_hand_profile("default_right")  # what the user starts from: the default hand
    cam = load_camera_profile("webcam_640x480")
    frames = list(synthetic_setup_frames(true, cam, 30, seed=11))
    markers = detect_markers(frames, template, cam)
    k = camera_matrix(cam)
    rep = learn_colors(((f.image, m) for f, m in zip(frames, markers, strict=True)), template, k)
    prof = apply_colors(template, {f: c.hsv_range for f, c in rep.colors.items()})
    fe = FrontEnd(prof, cam, {"denoise.scale": 1})
    obs = []
    for fr in frames:
        ft = fe.extract(fr)
        if ft.marker is not None:
            obs.append(Observation(ft.marker, ft.tips_px, ft.mask))
    return true, template, obs, k, prof


@pytest.fixture(scope="module")
def measured(observed):
    true, template, obs, k, prof = observed
    return true, template, measure_hand(obs, k, prof, name="measured")


def test_hand_length_without_the_middle_tip(observed):
    """A large hand's middle fingertip can leave the top of the image: the hand length then comes from
    the other fingers (within 5 %), not from the template."""
    true, _, obs, k, prof = observed
    hidden = []
    for o in obs:
        tips = o.tips_px.copy()
        tips[FINGERS.index("middle")] = np.nan
        hidden.append(Observation(o.marker, tips, o.mask))
    hm = measure_hand(hidden, k, prof)
    assert hm.fingers["middle"].method == "none"
    assert abs(hm.hand_length_mm / true.anthropometry.hand_length_mm - 1) < 0.05, hm.hand_length_mm


def test_segment_lengths_within_5_percent(measured):
    true, template, hm = measured
    assert not hm.warnings, hm.warnings
    worst = {}
    for f in FINGERS:
        t = getattr(true.fingers, f).lengths_mm.model_dump()
        m = getattr(hm.profile.fingers, f).lengths_mm.model_dump()
        errs = {n: m[n] / t[n] - 1 for n in t}
        worst[f] = max(abs(e) for e in errs.values())
        assert worst[f] < 0.05, (f, errs)
    # it measured, not copied: the default hand's lengths are 7-14 % off this hand's for index/little
    assert any(abs(d / t - 1) > 0.05 for f in ("index", "little")
               for d, t in zip(getattr(template.fingers, f).lengths_mm.model_dump().values(),
                               getattr(true.fingers, f).lengths_mm.model_dump().values(), strict=True))
    assert {hm.fingers[f].method for f in FINGERS[1:]} == {"axes"}


def test_hand_size_mp_joints_and_radii(measured):
    true, _template, hm = measured
    assert abs(hm.hand_breadth_mm / true.anthropometry.hand_breadth_mm - 1) < 0.05
    for f in FINGERS[1:]:
        err = np.subtract(getattr(hm.profile.fingers, f).base_mm[:2], getattr(true.fingers, f).base_mm[:2])
        assert np.hypot(*err) < 4.0, (f, err)  # MP joint where the finger axes meet
        rt = getattr(true.fingers, f).radii_mm.model_dump()
        for seg, r in hm.fingers[f].radii_mm.items():  # radii measured where the finger stands free
            assert abs(r / rt[seg] - 1) < 0.08, (f, seg, r, rt[seg])
    assert HandProfile.model_validate(hm.profile.model_dump(mode="json")).name == "measured"


def test_circle_and_line_fits_recover_known_geometry():
    rng = np.random.default_rng(0)
    c, r = np.array([12.0, 40.0]), 90.0
    ang = np.radians(rng.uniform(65, 115, 30))
    pts = c + r * np.column_stack([np.cos(ang), np.sin(ang)]) + rng.normal(0, 0.05, (30, 2))
    fc, fr, rms = fit_circle(pts)
    assert np.hypot(*(fc - c)) < 1.0 and abs(fr - r) < 1.0 and rms < 0.1
    lines = [(p, (p - c) / np.linalg.norm(p - c)) for p in pts]
    assert np.hypot(*(intersect_lines(lines) - c)) < 0.2
    assert intersect_lines(lines[:1] * 5) is None  # parallel lines: no answer


def test_without_a_sweep_it_falls_back_and_says_so(measured):
    true, template, _ = measured
    cam = load_camera_profile("webcam_640x480")
    from glovedrv.pose import Pose, WristPose
    from glovedrv.render import RenderOptions, SyntheticCamera

    sc = SyntheticCamera(true, cam, RenderOptions())
    obs = []
    for i in range(5):
        r = sc.render(Pose(np.zeros((5, 4)), WristPose((i * 3.0, 45.0, 420.0))))
        hp = r.truth["hand_pose"]
        from glovedrv.types import MarkerPose

        obs.append(Observation(MarkerPose(np.array(hp["rotation"]), np.array(hp["position_mm"]), np.zeros((4, 2))),
                               r.tips_px, r.mask))
    hm = measure_hand(obs, camera_matrix(cam), template)
    assert hm.fingers["index"].method == "template-base"
    assert any("sweep" in w for w in hm.warnings)
