"""The calibration capture of `glovedrv setup`: curl range, the motion's phases, per-finger couplings, schema."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.errors import ProfileError
from glovedrv.joints import DIP, FINGERS, MP_FLEX, PIP
from glovedrv.limits import limit_arrays
from glovedrv.profile.curl import curl_bounds_deg
from glovedrv.profile.io import load_hand_profile, save_profile
from glovedrv.profile.models import HandProfile
from glovedrv.setup.calibrate_hand import curl_ranges, phase_masks
from glovedrv.synergy import grasp_pose


@pytest.fixture(scope="module")
def prof():
    return load_hand_profile("default_right")


def _with(prof: HandProfile, **update) -> HandProfile:
    d = prof.model_dump(mode="python")
    d.update(update)
    return HandProfile.model_validate(d)


def test_curl_range_maps_the_open_hand_to_0_and_the_fist_to_1(prof):
    from glovedrv.sinks.opengloves import map_angles
    from glovedrv.sinks.osc import curl_splay

    open_a = grasp_pose(prof, 8.0, 15.0)
    fist_a = grasp_pose(prof, 85.0, 60.0)
    n = 20
    angles = np.concatenate([np.repeat(open_a[None], n, 0), np.repeat(fist_a[None], n, 0)])
    angles += np.random.default_rng(1).normal(0, 0.5, angles.shape)
    ranges, warnings = curl_ranges(angles, np.arange(2 * n) < n, np.arange(2 * n) >= n)
    assert not warnings and set(ranges) == set(FINGERS)
    user = _with(prof, curl_range=ranges)
    lo, hi = limit_arrays(user)
    for a, want in ((open_a, 0.0), (fist_a, 1.0)):
        curl, _ = curl_splay(a, lo, hi, user)
        assert np.allclose(curl, want, atol=0.02), curl
        cols = [MP_FLEX, PIP, DIP]
        og = map_angles(a, lo, hi, curl_deg=curl_bounds_deg(user, lo[:, cols].sum(1), hi[:, cols].sum(1)))
        assert np.allclose(og.curl, want, atol=0.02), og.curl
    # without a range the mapping is the joint limits', as before
    base, _ = curl_splay(fist_a, lo, hi)
    same, _ = curl_splay(fist_a, lo, hi, prof)
    assert np.array_equal(base, same) and base.max() < 0.95


def test_curl_range_without_a_fist_is_declined(prof):
    a = np.repeat(grasp_pose(prof, 5.0, 10.0)[None], 10, 0)
    ranges, warnings = curl_ranges(a, np.arange(10) < 5, np.arange(10) >= 5)
    assert ranges == {} and len(warnings) == 5


def test_phases_of_the_calibration_motion_are_its_holds(prof):
    from glovedrv.render.motion import load_motion

    m = load_motion("calibration", prof)
    t = np.arange(0, m.duration_s, 0.1)
    op, fist = phase_masks((t * 1e9).astype(int).tolist())
    a, _, _ = m.sample(t)
    assert np.all(a[op][:, 1:, PIP] < 1.0) and np.all(a[fist][:, 1:, PIP] > 99.0)
    # each long finger bends on its own, tips kept in view (the others straight) before the fist
    for j in range(1, 5):
        alone = (a[:, j, PIP] > 30) & np.all(np.delete(a[:, 1:, PIP], j - 1, axis=1) < 1.0, axis=1)
        assert alone.sum() >= 5, FINGERS[j]


def test_per_finger_coupling_changes_only_that_finger_and_defaults_are_unchanged(prof):
    pip = np.array([60.0, 60.0, 60.0, 60.0])
    base = grasp_pose(prof, pip, 20.0)
    assert np.allclose(base[1:, DIP], prof.synergies.dip_per_pip * pip)
    c = _with(prof, coupling={"ring": {"dip_from_pip": 0.9, "mp_from_pip": 0.5}})
    got = grasp_pose(c, pip, 20.0)
    assert got[3, DIP] == pytest.approx(54.0) and got[3, MP_FLEX] == pytest.approx(30.0)
    assert np.array_equal(np.delete(got, 3, axis=0), np.delete(base, 3, axis=0))


def test_schema_rejects_bad_couplings_and_curl_ranges(prof, tmp_path):
    p = tmp_path / "bad.yaml"
    for update, key in (({"coupling": {"index": {"dip_from_pip": 2.5, "mp_from_pip": 0.8}}}, "coupling.index"),
                        ({"curl_range": {"ring": {"open_deg": 50, "fist_deg": 55}}}, "curl_range.ring")):
        d = prof.model_dump(mode="python")
        d.update(update)
        import yaml

        p.write_text(yaml.safe_dump(d))
        with pytest.raises(ProfileError) as ei:
            load_hand_profile(p)
        assert key in str(ei.value)
    ok = _with(prof, coupling={"index": {"dip_from_pip": 0.8, "mp_from_pip": 0.7}},
               curl_range={"index": {"open_deg": 5, "fist_deg": 200}})
    save_profile(ok, p)
    back = load_hand_profile(p)
    assert back.coupling.index.dip_from_pip == 0.8 and back.curl_range.index.fist_deg == 200


def run_synthetic_setup(monkeypatch, tmp_path, capsys, name: str, hand, *, fps: int) -> tuple[int, str]:
    """`glovedrv setup NAME --source synthetic --synthetic-hand H --measure-hand --yes --no-tables` on ``hand``
    (saved to a file), with the posture prior's build (half a minute) stubbed out: the exit code and stdout."""
    from glovedrv.cli.main import main
    from glovedrv.setup import calibrate_steps
    from glovedrv.temporal import posture

    monkeypatch.setenv("GLOVEDRV_HOME", str(tmp_path / "home"))
    monkeypatch.setattr(calibrate_steps, "rebuild_priors", lambda *a, **k: None)
    monkeypatch.setattr(posture.PostureStrategy, "warm_up", lambda self: None)
    hp = tmp_path / f"{hand.name}.yaml"
    save_profile(hand, hp)
    rc = main(["setup", name, "--source", "synthetic", "--synthetic-hand", str(hp), "--measure-hand", "--yes",
               "--no-tables", "--frames", "12", "--calibration-fps", str(fps)])
    return rc, capsys.readouterr().out


def test_setup_on_a_synthetic_hand_writes_the_calibration(tmp_path, monkeypatch, capsys):
    """`glovedrv setup NAME --source synthetic --synthetic-hand H --measure-hand --yes` runs the calibration
    capture (on by default) and stores each finger's curl range. The posture prior's build (half a minute)
    is stubbed out here: the estimator then answers hidden fingers from its fallbacks, enough for the range."""
    from glovedrv.profile.scale import scaled

    hand = scaled(load_hand_profile("default_right"), 205.0, 95.0, name="big")
    rc, out = run_synthetic_setup(monkeypatch, tmp_path, capsys, "gus", hand, fps=5)
    assert rc == 0, out
    prof = load_hand_profile("gus")
    assert "calibration:" in out and "curl range: set for" in out
    got = {f: getattr(prof.curl_range, f) for f in FINGERS}
    assert sum(r is not None for r in got.values()) >= 4, got
    for f, r in got.items():
        if r is not None:
            assert r.fist_deg >= r.open_deg + 10, (f, r)  # the estimator without tables or prior: a shallow fist
    assert prof.anthropometry.hand_length_mm > 195  # measured: the shown hand, not the default 187 mm


def test_a_camera_user_is_cued_through_the_motion(tmp_path, monkeypatch):
    """On a real source the capture runs for the motion's duration and says each next step when it is due."""
    from glovedrv.profile.io import load_camera_profile
    from glovedrv.setup.calibrate_hand import CUES_S
    from glovedrv.setup.calibrate_steps import capture_calibration

    monkeypatch.setenv("GLOVEDRV_HOME", str(tmp_path / "home"))
    d = tmp_path / "frames"
    d.mkdir()
    import cv2

    img = np.zeros((480, 640, 3), np.uint8)
    for i in range(40):
        cv2.imwrite(str(d / f"{i:03d}.png"), img)
    said: list[str] = []
    cam = load_camera_profile("webcam_640x480")
    prof = load_hand_profile("default_right")
    frames = capture_calibration(f"images:{d}", prof, prof, cam, seed=0, fps=2.0, say=said.append)
    assert len(frames) == 35  # 17 s at 2 frames/s, from a folder of 40
    cues = [s.removeprefix("  now: ") for s in said if s.startswith("  now: ")]
    ts = [(f.timestamp_ns - frames[0].timestamp_ns) / 1e9 for f in frames]
    assert cues == [c for t, c in CUES_S if t <= ts[-1]], (cues, ts[-1])


def test_a_coupling_changes_the_table_and_prior_keys_and_its_absence_does_not(prof):
    from glovedrv.estimation.tables import geometry_hash
    from glovedrv.temporal.posture_model import geometry_key

    c = _with(prof, coupling={"index": {"dip_from_pip": 0.9, "mp_from_pip": 0.7}})
    assert geometry_hash(c) != geometry_hash(prof) and geometry_key(c, 100, 0) != geometry_key(prof, 100, 0)
    same = _with(prof, coupling={"source": "nothing fitted"})
    assert geometry_hash(same) == geometry_hash(prof) and geometry_key(same, 100, 0) == geometry_key(prof, 100, 0)
