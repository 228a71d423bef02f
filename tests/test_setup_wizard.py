"""`glovedrv setup`: the whole sequence, non-interactively, on the synthetic camera into a temporary store."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.cli.main import main
from glovedrv.estimation.tables import geometry_hash, load_tables
from glovedrv.joints import FINGERS
from glovedrv.profile.io import load_hand_profile, save_profile
from glovedrv.profile.store import ProfileStore
from glovedrv.setup.wizard import SetupOptions, run_setup, tables_available


@pytest.fixture
def home(tmp_path, monkeypatch):
    monkeypatch.setenv("GLOVEDRV_HOME", str(tmp_path / "home"))
    return tmp_path / "home"


def _odd_hand_file(tmp_path):
    from test_setup_hand import odd_hand

    p = tmp_path / "odd.yaml"
    save_profile(odd_hand(), p)
    return p


@pytest.mark.skipif(not tables_available(), reason="the table generator (glovedrv.estimation.tablegen) is absent")
def test_setup_end_to_end_measures_learns_builds_tables_and_selects(home, tmp_path, capsys):
    odd = _odd_hand_file(tmp_path)
    rc = main(["setup", "alice", "--source", "synthetic", "--measure-hand", "--synthetic-hand", str(odd),
               "--frames", "24", "--table-poses", "2000", "--workers", "1", "--yes", "--no-calibrate-hand"])
    out = capsys.readouterr().out
    assert rc == 0, out
    prof = load_hand_profile("alice")  # by name: found in the store, validated
    assert (home / "hands" / "alice.yaml").is_file()
    store = ProfileStore()
    assert store.current().hand == "alice" and store.current().camera == "webcam_640x480"
    # colours learned and stored for every finger
    assert all(getattr(prof.markers.tips, f).hsv_range is not None for f in FINGERS)
    # the measured hand is the odd one, not the default
    true = load_hand_profile(odd)
    for f in FINGERS:
        t = sum(getattr(true.fingers, f).lengths_mm.model_dump().values())
        m = sum(getattr(prof.fingers, f).lengths_mm.model_dump().values())
        assert abs(m / t - 1) < 0.05, (f, m, t)
    # tables: stored in the store, referenced by the profile, built for this very geometry
    assert prof.tables == "../tables/alice"
    tdir = (home / "hands" / prof.tables).resolve()
    assert tdir == (home / "tables" / "alice").resolve()
    ts = load_tables(tdir, prof, strict=True)
    assert ts.meta.geometry_hash == geometry_hash(prof)
    assert "saved hand profile 'alice'" in out and "glovedrv run --profile alice" in out


def test_setup_by_size_without_tables_and_the_profile_alias(home, capsys):
    rc = main(["profile", "setup", "bob", "--hand-length", "175", "--hand-breadth", "80", "--no-tables",
               "--no-calibrate-hand",
               "--skip-colors", "--yes"])
    assert rc == 0, capsys.readouterr().err
    prof = load_hand_profile("bob")
    assert prof.anthropometry.hand_length_mm == 175.0 and prof.tables is None
    assert prof.markers.tips.index.hsv_range is None  # colours skipped
    assert "tables: skipped" in capsys.readouterr().out
    # a second run does not overwrite without --force (exit 2, one line naming the profile)
    assert main(["setup", "bob", "--hand-length", "175", "--hand-breadth", "80", "--no-tables", "--yes"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'bob' already exists" in err[0]


def test_bad_flags_are_usage_errors(home, capsys):
    assert main(["setup", "c", "--hand-length", "175", "--yes"]) == 2
    assert "give both --hand-length" in capsys.readouterr().err
    assert main(["setup", "c", "--hand-length", "900", "--hand-breadth", "80", "--yes"]) == 2
    assert "--hand-length 900" in capsys.readouterr().err
    assert main(["setup", "../evil", "--no-tables", "--yes"]) == 2
    assert "invalid profile name" in capsys.readouterr().err
    assert not (home / "hands").exists()


def test_calibrate_step_on_rendered_boards_and_colour_only_run(home):
    res = run_setup(SetupOptions(name="carol", calibrate=True, tables=False, frames=8, calibrate_hand=False))
    cam = res.camera
    assert cam.calibrated and cam.name == "carol-camera"
    assert abs(cam.intrinsics.fx / 554.26 - 1) < 0.01 and abs(cam.intrinsics.fy / 554.26 - 1) < 0.01
    assert ProfileStore().current().camera == "carol-camera"
    # no hand flags: the starting geometry is kept, colours learned
    assert res.profile.fingers.index.lengths_mm == load_hand_profile("default_right").fingers.index.lengths_mm
    assert res.profile.markers.tips.thumb.hsv_range is not None
    assert np.isfinite(res.profile.anthropometry.hand_length_mm)


def test_setup_from_an_image_folder(home, tmp_path):
    """A non-synthetic source (``images:DIR``) goes through the generic capture path."""
    import cv2

    from glovedrv.profile.io import load_camera_profile
    from glovedrv.setup.wizard import synthetic_setup_frames

    d = tmp_path / "shots"
    d.mkdir()
    hand, cam = load_hand_profile("default_right"), load_camera_profile("webcam_640x480")
    for fr in synthetic_setup_frames(hand, cam, 16, seed=5):
        cv2.imwrite(str(d / f"{fr.seq:03d}.png"), fr.image)
    res = run_setup(SetupOptions(name="dora", source=f"images:{d}", measure_hand=True, frames=16, tables=False,
                                 calibrate_hand=False))
    for f in FINGERS[1:]:
        t = sum(getattr(hand.fingers, f).lengths_mm.model_dump().values())
        m = sum(getattr(res.profile.fingers, f).lengths_mm.model_dump().values())
        assert abs(m / t - 1) < 0.05, (f, m, t)


def test_questions_are_asked_only_on_a_terminal(home, monkeypatch, capsys):
    import sys

    answers = iter(["n", "t", "180", "82"])
    monkeypatch.setattr("builtins.input", lambda prompt="": next(answers))
    monkeypatch.setattr(sys.stdin, "isatty", lambda: True, raising=False)
    assert main(["setup", "eve", "--no-tables", "--skip-colors", "--no-calibrate-hand"]) == 0
    assert load_hand_profile("eve").anthropometry.hand_length_mm == 180.0
    monkeypatch.setattr("builtins.input", lambda prompt="": pytest.fail("asked despite --yes"))
    assert main(["setup", "fay", "--no-tables", "--skip-colors", "--yes", "--no-calibrate-hand"]) == 0
