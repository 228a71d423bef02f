"""Motion files: strict validation, interpolation through keyframes, the built-ins."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from glovedrv.errors import ProfileError
from glovedrv.render.motion import list_motions, load_motion

GOOD = {
    "name": "t",
    "fps": 10,
    "keyframes": [
        {"t": 0, "angles_deg": {"index": {"pip": 0}}},
        {"t": 1.0, "angles_deg": {"index": {"pip": 90}}, "wrist": {"rotation_deg": [0, 20, 0]}},
        {"t": 2.5, "angles_deg": {"index": {"pip": 30}}},
    ],
}


def _write(tmp_path, data, name="m.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def test_interpolation_passes_through_keyframes_and_stays_within_them(tmp_path):
    m = load_motion(_write(tmp_path, GOOD))
    assert m.duration_s == 2.5 and m.frame_count == 26
    for t, pip in ((0, 0), (1.0, 90), (2.5, 30)):
        assert m.pose_at(t).angles_deg[1, 2] == pytest.approx(pip)
    a, _, rot = m.sample(np.linspace(0, 2.5, 251))
    assert a[:, 1, 2].min() >= -1e-9 and a[:, 1, 2].max() <= 90 + 1e-9  # monotone spline: no overshoot
    assert np.all(np.abs(np.diff(a[:, 1, 2])) < 3.0)  # smooth: no jumps between 10 ms samples
    assert rot[-1, 1] == pytest.approx(20)  # a wrist given once carries over
    assert np.isnan(a[:, 1, 3]).all()  # dip never given: from the synergy at render time
    assert (a[:, 2, :3] == 0).all()  # joints never given: 0
    assert m.pose_at(99).angles_deg[1, 2] == pytest.approx(30)  # clamped to the end


@pytest.mark.parametrize("kind", ["linear", "ease"])
def test_other_interpolations(tmp_path, kind):
    m = load_motion(_write(tmp_path, {**GOOD, "interpolation": kind}))
    mid = m.pose_at(0.5).angles_deg[1, 2]
    assert mid == pytest.approx(45)  # both are symmetric about a span's middle
    q = m.pose_at(0.25).angles_deg[1, 2]
    assert q == pytest.approx(22.5) if kind == "linear" else q < 22.5


def test_grasp_shorthand_uses_the_synergies(tmp_path, hand):
    data = {"name": "g", "keyframes": [{"t": 0, "grasp": {"pip": 60, "thumb_cm": 40}},
                                       {"t": 1, "grasp": {"pip": [10, 20, 30, 40], "thumb_cm": 0}}]}
    m = load_motion(_write(tmp_path, data), hand)
    a = m.pose_at(0).angles_deg
    assert a[1, 2] == pytest.approx(60)
    assert a[1, 0] == pytest.approx(float(np.polyval([*hand.synergies.mp_from_pip, 0], 60)))
    assert np.isnan(a[1, 3])  # DIP left to the synergy
    np.testing.assert_allclose(m.pose_at(1).angles_deg[1:, 2], [10, 20, 30, 40])


@pytest.mark.parametrize("patch, key", [
    ({"bogus": 1}, "bogus"),
    ({"fps": -5}, "fps"),
    ({"fps": "fast"}, "fps"),
    ({"interpolation": "cubic"}, "interpolation"),
    ({"keyframes": []}, "keyframes"),
    ({"keyframes": [{"t": 0}, {"t": 0}]}, "keyframes[1].t"),
    ({"keyframes": [{"t": -1}]}, "keyframes[0].t"),
    ({"keyframes": [{"angles_deg": {}}]}, "keyframes[0].t"),
    ({"keyframes": [{"t": 0, "angle_deg": {}}]}, "keyframes[0].angle_deg"),
    ({"keyframes": [{"t": 0, "angles_deg": {"index": {"pipp": 3}}}]}, "keyframes[0].angles_deg.index.pipp"),
    ({"keyframes": [{"t": 0, "angles_deg": {"pinky": {"pip": 3}}}]}, "keyframes[0].angles_deg.pinky"),
    ({"keyframes": [{"t": 0, "angles_deg": {"index": {"pip": "x"}}}]}, "keyframes[0].angles_deg.index.pip"),
    ({"keyframes": [{"t": 0, "grasp": {"pip": 3, "thumb": 3}}]}, "keyframes[0].grasp.thumb"),
    ({"keyframes": [{"t": 0, "grasp": {"pip": [1, 2]}}]}, "keyframes[0].grasp.pip"),
    ({"keyframes": [{"t": 0, "wrist": {"position_mm": [0, 0, -5]}}]}, "keyframes[0].wrist.position_mm"),
    ({"keyframes": [{"t": 0, "wrist": {"rotation": [0, 0, 0]}}]}, "keyframes[0].wrist.rotation"),
])
def test_bad_motion_files_name_file_and_key(tmp_path, patch, key):
    p = _write(tmp_path, {**GOOD, **patch})
    with pytest.raises(ProfileError) as e:
        load_motion(p)
    assert e.value.key == key
    assert str(p) in str(e.value)


def test_unparseable_and_missing_files(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("keyframes: [t: 0\n")
    with pytest.raises(ProfileError, match="bad.yaml"):
        load_motion(p)
    with pytest.raises(ProfileError, match="no motion named"):
        load_motion("no_such_motion")
    with pytest.raises(ProfileError, match="not found"):
        load_motion(tmp_path / "missing.yaml")


def test_builtin_motions_load_and_cover_the_brief():
    names = set(list_motions())
    assert {"open_to_fist", "scissors", "grasp_ball", "thumb_curl", "hidden_motion", "wrist_tilt", "demo"} <= names
    for n in names:
        m = load_motion(n)
        a, pos, _ = m.sample(np.linspace(0, m.duration_s, 40))
        assert m.duration_s > 0 and m.fps > 0
        assert np.isfinite(pos).all() and (pos[:, 2] > 0).all()
        assert np.isfinite(np.delete(a, 3, axis=2)).all()  # only dip / ip may be NaN (synergy)
    assert load_motion("demo").duration_s >= 20


def test_hidden_motion_moves_while_hidden(hand, camera):
    from glovedrv.render import SyntheticCamera

    cam = SyntheticCamera(hand, camera)
    m = load_motion("hidden_motion", hand)
    hidden = []
    for t in np.arange(1.0, 3.5, 0.2):
        res = cam.render(m.pose_at(t))
        hidden.append((res.tip_visible_fraction[1] < 0.05, res.angles_deg[1, 2]))
    pips = [p for h, p in hidden if h]
    assert len(pips) >= 8 and max(pips) - min(pips) > 15  # index PIP changes by >15 deg while its tip is hidden


def test_smooth_interpolation_never_leaves_the_keyframe_range():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from glovedrv.render.motion import motion_from_dict

    @settings(max_examples=40, deadline=None)
    @given(st.lists(st.tuples(st.floats(0.05, 2.0), st.floats(0, 100)), min_size=2, max_size=8))
    def check(steps):
        t, frames = 0.0, []
        for dt, pip in steps:
            frames.append({"t": t, "angles_deg": {"middle": {"pip": pip}}})
            t += dt
        m = motion_from_dict({"name": "h", "keyframes": frames})
        ts = np.linspace(0, m.duration_s, 200)
        a = m.sample(ts)[0][:, 2, 2]
        times, vals = m.times_s, m.angles_deg[:, 2, 2]
        for k in range(len(times) - 1):  # within each span, between its two keyframes (monotone cubic)
            sel = (ts >= times[k]) & (ts <= times[k + 1])
            lo, hi = min(vals[k], vals[k + 1]), max(vals[k], vals[k + 1])
            assert np.all(a[sel] >= lo - 1e-9) and np.all(a[sel] <= hi + 1e-9)

    check()
