"""Online hand size (glovedrv.estimation.handsize): the hand's scale from open-hand fingertips, and the
pipeline reading every frame as the profile's hand."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.errors import UsageError
from glovedrv.estimation.handsize import OPEN_POSE_DEG, HandSize, HandSizeSettings, finger_rays, finger_scales
from glovedrv.features.frontend import FrontEnd
from glovedrv.hookspecs import ComponentContext
from glovedrv.kinematics import HandGeometry, forward
from glovedrv.pipeline import build_pipeline
from glovedrv.plugins import collect, get_plugin_manager
from glovedrv.pose import Pose, WristPose
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.profile.scale import scaled
from glovedrv.render import RenderOptions, SyntheticCamera
from glovedrv.settings import Settings
from glovedrv.types import Features, Frame, MarkerPose

PROF = load_hand_profile("default_right")
CAM = load_camera_profile("webcam_640x480")
WRIST = WristPose((5.0, -5.0, 360.0), (4.0, -6.0, 3.0))


def _hand(k: float, prof=PROF):
    a = prof.anthropometry
    return scaled(prof, a.hand_length_mm * k, a.hand_breadth_mm * k, name=f"k{k}")


def _open(flex: float = 1.0) -> np.ndarray:
    a = np.zeros((5, 4))
    a[1:] = np.asarray(OPEN_POSE_DEG) * flex
    a[1:, 1] = (4.0, 0.0, -3.0, -6.0)  # the fingers spread a little
    a[0] = (10.0, 15.0, 5.0, 5.0)
    return a


def _features(hand, angles, wrist=WRIST, seq=0) -> Features:
    """Exact features: the hand's FK tips projected through the camera (no image)."""
    geom = HandGeometry.from_profile(hand)
    r = wrist.rotation_matrix()
    tips = forward(angles, geom)[:, 3] @ r.T + np.asarray(wrist.position_mm)
    k = CAM.intrinsics
    px = np.column_stack([k.fx * tips[:, 0] / tips[:, 2] + k.cx, k.fy * tips[:, 1] / tips[:, 2] + k.cy])
    marker = MarkerPose(r, np.asarray(wrist.position_mm, float), np.zeros((4, 2)))
    return Features(seq, seq * 33_333_333, (640, 480), marker, px, np.ones(5, bool), None)


@pytest.mark.parametrize("k", [0.85, 1.0, 1.12])
@pytest.mark.parametrize("side", ["right", "left"])
def test_an_open_finger_reads_its_hand_scale_exactly(k, side):
    prof = PROF if side == "right" else load_hand_profile("default_left")
    geom = HandGeometry.from_profile(prof)
    got = finger_scales(_features(_hand(k, prof), _open()), finger_rays(geom, OPEN_POSE_DEG), CAM, geom.mirror)
    assert np.isnan(got[0])  # the thumb gives no reading
    assert np.allclose(got[1:], k, atol=3e-4), got  # the profile rounds to 0.01 mm


def test_a_bent_finger_reads_smaller_and_a_hidden_one_not_at_all():
    geom = HandGeometry.from_profile(PROF)
    rays = finger_rays(geom, OPEN_POSE_DEG)
    bent = finger_scales(_features(PROF, _open(6.0)), rays, CAM)
    assert all(v < 0.97 for v in bent[1:]), bent
    f = _features(PROF, _open())
    f = Features(f.seq, f.timestamp_ns, f.image_size, f.marker, f.tips_px, np.array([1, 0, 1, 1, 1], bool), None)
    assert np.isnan(finger_scales(f, rays, CAM)[1])


def test_the_estimate_follows_open_frames_and_keeps_through_a_fist():
    big = _hand(1.1)
    hs = HandSize(PROF, CAM)
    assert hs.scale == 1.0
    one = _features(big, _open(), seq=0)
    hs.observe(Features(one.seq, one.timestamp_ns, one.image_size, one.marker, one.tips_px,
                        np.array([1, 1, 0, 0, 0], bool), None))
    assert hs.scale == 1.0 and hs.readings == 0  # one long finger in view: no reading, the profile's size
    for i in range(10):
        hs.observe(_features(big, _open(0.5 + 0.05 * i), seq=i))
    # flatter than the open pose the readings assume: a little large, never small
    assert 1.1 <= hs.scale <= 1.1 * 1.02
    for i in range(200):  # a fist held with the tips in view barely moves it
        hs.observe(_features(big, _open(8.0), seq=100 + i))
    assert hs.scale > 1.07
    hs.reset()
    assert hs.scale == 1.0 and hs.readings == 0
    f = _features(big, _open(), seq=0)  # after a reset nothing of the old hand is left: one finger gives nothing
    hs.observe(Features(f.seq, f.timestamp_ns, f.image_size, f.marker, f.tips_px, np.array([1, 0, 1, 0, 0], bool),
                        None))
    assert hs.scale == 1.0 and hs.readings == 0


def test_one_wild_reading_does_not_move_the_estimate():
    hs = HandSize(PROF, CAM)
    for i in range(10):
        hs.observe(_features(PROF, _open(), seq=i))
    s0 = hs.scale
    hs.observe(_features(_hand(1.18), _open(), seq=10))  # one frame of a far bigger hand (a mis-detection)
    assert hs.scale == pytest.approx(s0, abs=1e-9)


def test_readings_are_bounded():
    hs = HandSize(PROF, CAM)
    for i in range(20):
        hs.observe(_features(_hand(1.4), _open(), seq=i))
    assert HandSizeSettings().max_scale - 0.015 < hs.scale <= HandSizeSettings().max_scale


def test_apply_makes_a_scaled_hand_read_as_the_profile_hand():
    """Rescaled features of a hand s times the profile's are the profile hand's own features."""
    hs = HandSize(PROF, CAM)
    hs.scale = 1.1
    big = _features(_hand(1.1), _open(3.0))
    got = hs.apply(big)
    assert np.allclose(got.marker.position_mm, np.asarray(WRIST.position_mm) / 1.1)
    geom = HandGeometry.from_profile(PROF)
    rays = finger_rays(geom, OPEN_POSE_DEG)
    # in the rescaled scene the fingers read the profile's size (bent 3x the open pose: a little under 1)
    virtual = WristPose(tuple(np.asarray(WRIST.position_mm) / 1.1), WRIST.rotation_deg)
    want = finger_scales(_features(PROF, _open(3.0), virtual), rays, CAM)[1:]
    assert np.allclose(finger_scales(got, rays, CAM)[1:], want, atol=3e-4) and max(want) < 0.97
    assert got.tips_px is big.tips_px and hs.apply(Features(0, 0, (640, 480), None, big.tips_px, big.tip_visible,
                                                            None)).marker is None


def _rendered(hand, n=8, seed=3):
    cam = SyntheticCamera(hand, CAM, RenderOptions(seed=seed, noise_sigma=2.0, background="texture"))
    fe = FrontEnd(PROF, CAM)
    out = []
    for i in range(n):
        a = _open(0.7 + 0.1 * i)  # about the relaxed open hand the reading assumes
        w = WristPose((5.0 + i, -5.0, 360.0 - 3 * i), (4.0, -6.0 + i, 3.0))
        out.append(fe.extract(Frame(cam.render(Pose(a, w, hand.hand), seq=i).image, i, i * 33_333_333)))
    return out


@pytest.mark.parametrize("k", [0.9, 1.0, 1.1])
def test_a_rendered_hand_of_another_size_is_recovered_from_its_open_hand(k):
    """Through the front end (tip detection, marker pose): a few open-hand frames give the size within 3 %."""
    hs = HandSize(PROF, CAM)
    for f in _rendered(_hand(k)):
        hs.observe(f)
    assert hs.readings >= 5
    assert hs.scale == pytest.approx(k, rel=0.03)


def _pipe(**settings):
    return build_pipeline(ComponentContext(PROF, CAM, settings), collect(get_plugin_manager(load_entrypoints=False)))


def test_the_pipeline_learns_the_size_keeps_it_through_a_cut_and_reports_the_measured_wrist():
    big = _hand(1.1)
    pipe = _pipe(policy="tables")
    assert pipe.size is not None
    feats = _rendered(big)
    ests = [pipe.estimate_features(f) for f in feats]
    assert pipe.size.scale == pytest.approx(1.1, rel=0.03)
    assert np.allclose(ests[-1].wrist.position_mm, feats[-1].marker.position_mm)  # the measured wrist
    assert not np.allclose(pipe.history[-1].wrist.position_mm, feats[-1].marker.position_mm)  # strategies' scene
    pipe.forget_motion("test")
    assert pipe.size.scale == pytest.approx(1.1, rel=0.03)
    pipe.reset()
    assert pipe.size.scale == 1.0


def test_a_larger_hand_is_read_as_flexed_as_it_is():
    """A 10 % larger hand, fingers bent 25 deg PIP with their tips in view: IK reads less flexion without the
    size than with it."""
    big = _hand(1.1)
    a = _open()
    a[1:, 0], a[1:, 2], a[1:, 3] = 15.0, 25.0, 17.0
    frames = [_features(big, _open(), seq=i) for i in range(5)] + [_features(big, a, seq=5)]
    err = {}
    for on in (True, False):
        pipe = _pipe(policy="tables", online_size=on, filter=False)
        for f in frames:
            est = pipe.estimate_features(f)
        err[on] = float(np.abs(est.angles_deg[1:, [0, 2]] - a[1:, [0, 2]]).mean())
    assert err[True] < 2.0 and err[False] > 2 * err[True], err


def test_off_in_the_thesis_policy_and_by_setting():
    assert _pipe(policy="thesis").size is None
    assert _pipe(policy="best", online_size=False).size is None
    assert _pipe(policy="thesis", online_size=True).size is not None
    with pytest.raises(UsageError, match="online_size"):
        Settings(online_size="yes")  # type: ignore[arg-type]


def test_estimate_takes_online_size_on_and_off(tmp_path, capsys, monkeypatch):
    import glovedrv.pipeline as pl
    from glovedrv.cli.main import main

    assert main(["render", "--motion", "open_to_fist", "--out", str(tmp_path), "--frames", "2", "--fps", "10"]) == 0
    capsys.readouterr()
    seen = []
    real = pl.online_size
    monkeypatch.setattr(pl, "online_size", lambda ctx: seen.append(ctx.settings.online_size) or real(ctx))
    for flag in ("--no-online-size", "--online-size"):
        assert main(["estimate", str(tmp_path), flag]) == 0
    assert seen == [False, True]
    assert len(capsys.readouterr().out.strip().splitlines()) == 4


def test_the_daemon_status_shows_the_learnt_hand_scale():
    from test_daemon_doubles import PipelineDouble, SourceDouble, run_daemon

    class Sized(PipelineDouble):
        def __init__(self) -> None:
            super().__init__()
            self.size = HandSize(PROF, CAM)
            self.size.scale = 1.0834567

    d = run_daemon(SourceDouble(n=3, fps=200), [Sized(), PipelineDouble()], [])
    assert d.status()["pipeline"]["hand_scale"] == [1.0835, None]


def test_the_outline_reach_of_a_larger_hand_reads_as_the_profile_hands():
    from glovedrv.features.outline import FingerSectors, finger_reach

    sectors = FingerSectors.from_profile(PROF)

    def reach(hand, angles, w):
        sc = SyntheticCamera(hand, CAM, RenderOptions(markers=True))
        lens = sc.lens_for((640, 480))
        mask = sc.render_silhouette(angles, w, (640, 480))
        return finger_reach(mask, sectors, w.rotation_matrix(), w.position_mm, lens.fx, lens.fy, lens.cx, lens.cy)

    a = _open()
    a[3, 0], a[3, 2] = 40.0, 60.0  # the ring finger bent
    big = _features(_hand(1.1), a)
    big = Features(0, 0, big.image_size, big.marker, big.tips_px, big.tip_visible, None,
                   finger_reach_mm=reach(_hand(1.1), a, WRIST))
    own = reach(PROF, a, WristPose(tuple(np.asarray(WRIST.position_mm) / 1.1), WRIST.rotation_deg))
    hs = HandSize(PROF, CAM)
    hs.scale = 1.1
    got = hs.apply(big).finger_reach_mm
    assert np.isnan(got[0]) and np.allclose(got[1:], own[1:], atol=3.0), (got, own)
    assert np.all(np.abs(big.finger_reach_mm[1:] - own[1:]) > 6.0)  # as measured, the larger hand reaches farther


def test_an_estimate_near_1_is_applied_as_1():
    hs = HandSize(PROF, CAM)
    for i in range(10):
        hs.observe(_features(_hand(1.03), _open(), seq=i))
    assert hs.estimate == pytest.approx(1.03, abs=0.006) and hs.scale == 1.0
    f = _features(_hand(1.03), _open())
    assert hs.apply(f) is f  # the profile's hand, read as it is


def test_a_finger_seen_open_before_it_curled_still_counts():
    """Ring and little seen open, then curled out of sight while index and middle stay in view a little bent
    (reading some 3 % low, within the release band): the scale keeps what the open ring and little showed
    (each finger's own envelope) instead of sinking to the bent two's readings."""
    big = _hand(1.1)
    hs = HandSize(PROF, CAM)
    for i in range(12):
        hs.observe(_features(big, _open(), seq=i))
    rays = finger_rays(HandGeometry.from_profile(PROF), OPEN_POSE_DEG)
    for i in range(200):
        f = _features(big, _open(1.7), seq=12 + i)
        f = Features(f.seq, f.timestamp_ns, f.image_size, f.marker, f.tips_px, np.array([1, 1, 1, 0, 0], bool), None)
        hs.observe(f)
    bent = max(finger_scales(f, rays, CAM)[1:3])
    assert bent < 1.06 and hs.scale > 0.5 * (bent + 1.1) - 0.003
