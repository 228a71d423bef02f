"""The per-user profile store and `glovedrv profile ...`. GLOVEDRV_HOME is a fresh tmp dir per
test (tests/conftest.py)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from glovedrv.cli.main import main
from glovedrv.errors import ProfileError
from glovedrv.kinematics import HandGeometry, forward
from glovedrv.profile.io import load_camera_profile, load_hand_profile, resolve, user_store_dir
from glovedrv.profile.scale import anthropometric_profile
from glovedrv.profile.store import DEFAULT_SELECTION, ProfileStore, check_name, mirrored
from glovedrv.render.motion import resolve_motion


def run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(["profile", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_store_dir_env(monkeypatch, tmp_path):
    monkeypatch.setenv("GLOVEDRV_HOME", str(tmp_path / "h"))
    assert user_store_dir() == tmp_path / "h"
    monkeypatch.delenv("GLOVEDRV_HOME")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    assert user_store_dir() == tmp_path / "xdg" / "glovedrv"
    assert ProfileStore().kind_dir("camera") == tmp_path / "xdg" / "glovedrv" / "cameras"


def test_create_scales_the_default_hand(capsys):
    rc, out, err = run(capsys, "create", "alice", "--hand-length", "170", "--hand-breadth", "75")
    assert rc == 0, err
    path = ProfileStore().user_path("alice", "hand")
    assert path.is_file() and str(path) in out
    prof = load_hand_profile("alice")  # resolvable by name everywhere (--profile alice)
    assert resolve("alice") == path
    ref = load_hand_profile("default_right")
    assert prof.name == "alice" and prof.hand == "right"
    assert prof.anthropometry.hand_length_mm == 170.0 and prof.anthropometry.hand_breadth_mm == 75.0
    k = 170.0 / ref.anthropometry.hand_length_mm
    for f in ("index", "middle", "thumb"):
        a = getattr(prof.fingers, f).lengths_mm.model_dump()
        b = getattr(ref.fingers, f).lengths_mm.model_dump()
        for seg in a:
            assert a[seg] == pytest.approx(b[seg] * k, abs=0.02)
    # it is a usable hand: FK runs and the middle fingertip is shorter than the default's
    tip = forward(np.zeros((1, 5, 4)), HandGeometry.from_profile(prof))[0, 2, 3]
    tip_ref = forward(np.zeros((1, 5, 4)), HandGeometry.from_profile(ref))[0, 2, 3]
    assert 0.85 < tip[1] / tip_ref[1] < 0.95


def test_create_refuses_existing_and_bad_sizes(capsys):
    assert run(capsys, "create", "bob", "--hand-length", "180", "--hand-breadth", "80")[0] == 0
    before = ProfileStore().user_path("bob", "hand").read_text()
    rc, _, err = run(capsys, "create", "bob", "--hand-length", "190", "--hand-breadth", "85")
    assert rc == 2 and "already exists" in err and "--force" in err and len(err.strip().splitlines()) == 1
    assert ProfileStore().user_path("bob", "hand").read_text() == before
    assert run(capsys, "create", "bob", "--hand-length", "190", "--hand-breadth", "85", "--force")[0] == 0
    assert load_hand_profile("bob").anthropometry.hand_length_mm == 190.0
    rc, _, err = run(capsys, "create", "x", "--hand-length", "-5", "--hand-breadth", "80")
    assert rc == 2 and "--hand-length" in err
    rc, _, err = run(capsys, "create", "x", "--hand-length", "180")
    assert rc == 2 and "--hand-breadth" in err
    # shadowing a built-in needs --force
    rc, _, err = run(capsys, "create", "default_right", "--hand-length", "180", "--hand-breadth", "80")
    assert rc == 2 and "built-in" in err


def test_create_from_and_mirror(capsys):
    assert run(capsys, "create", "r", "--hand-length", "200", "--hand-breadth", "90")[0] == 0
    assert run(capsys, "create", "l", "--from", "r", "--hand", "left")[0] == 0
    r, l = load_hand_profile("r"), load_hand_profile("l")
    assert l.hand == "left" and l.anthropometry == r.anthropometry
    for f in ("thumb", "index", "little"):
        gr, gl = getattr(r.fingers, f), getattr(l.fingers, f)
        assert gl.base_mm == [-gr.base_mm[0], gr.base_mm[1], gr.base_mm[2]]
        assert gl.lengths_mm == gr.lengths_mm
    # mirroring the anthropometric right hand gives the anthropometric left hand
    a_r = anthropometric_profile(200, 90, hand="right", name="q")
    a_l = anthropometric_profile(200, 90, hand="left", name="q")
    assert mirrored(a_r, "left").fingers == a_l.fingers
    assert mirrored(a_r, "left").palm == a_l.palm
    # --from a path, rescaled; synergies kept
    src = ProfileStore().user_path("r", "hand")
    assert run(capsys, "create", "s", "--from", str(src), "--hand-length", "150", "--hand-breadth", "70")[0] == 0
    s = load_hand_profile("s")
    assert s.synergies == r.synergies and s.fingers.index.lengths_mm.proximal < r.fingers.index.lengths_mm.proximal


@pytest.mark.parametrize("bad", ["../evil", "a/b", ".hidden", "", "x" * 65, "a..b", "/abs", "name with space",
                                 "nul\x00", "ä"])
def test_names_are_sanitised(capsys, bad, tmp_path):
    with pytest.raises(ProfileError):
        check_name(bad)
    rc, _, err = run(capsys, "create", bad, "--hand-length", "180", "--hand-breadth", "80")
    assert rc == 2 and "invalid profile name" in err
    p = tmp_path / "src.yaml"
    ProfileStore().export("default_right", p)
    rc, _, err = run(capsys, "import", str(p), "--name", bad)
    assert rc == 2 and "invalid profile name" in err
    store = ProfileStore()
    assert not any(store.root.rglob("*.yaml")), list(store.root.rglob("*"))
    assert not (tmp_path.parent / "evil.yaml").exists()


def test_import_name_key_must_be_a_valid_name(tmp_path, capsys):
    doc = yaml.safe_load(Path(resolve("default_right")).read_text())
    doc["name"] = "../../etc/passwd"
    p = tmp_path / "x.yaml"
    p.write_text(yaml.safe_dump(doc))
    rc, _, err = run(capsys, "import", str(p))
    assert rc == 2 and "--name" in err and "name" in err
    assert run(capsys, "import", str(p), "--name", "ok")[0] == 0
    assert load_hand_profile("ok").name == "ok"


def test_import_validates_first_and_never_overwrites(tmp_path, capsys):
    good = tmp_path / "good.yaml"
    ProfileStore().export("default_right", good)
    doc = yaml.safe_load(good.read_text())
    doc["fingers"]["index"]["lengths_mm"]["proximal"] = -1
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    rc, _, err = run(capsys, "import", str(bad), "--name", "carol")
    assert rc == 2 and "fingers.index.lengths_mm.proximal" in err and str(bad) in err
    assert not ProfileStore().user_path("carol", "hand").exists()

    assert run(capsys, "import", str(good), "--name", "carol")[0] == 0
    stored = ProfileStore().user_path("carol", "hand")
    before = stored.read_bytes()
    doc["fingers"]["index"]["lengths_mm"]["proximal"] = 55.0
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump(doc))
    rc, _, err = run(capsys, "import", str(other), "--name", "carol")
    assert rc == 2 and "already exists" in err
    assert stored.read_bytes() == before
    assert run(capsys, "import", str(other), "--name", "carol", "--force")[0] == 0
    assert load_hand_profile("carol").fingers.index.lengths_mm.proximal == 55.0
    # a camera file
    cam = tmp_path / "cam.yaml"
    ProfileStore().export("webcam_640x480", cam)
    assert run(capsys, "import", str(cam), "--name", "mycam")[0] == 0
    assert ProfileStore().user_path("mycam", "camera").is_file()
    assert load_camera_profile("mycam").intrinsics.fx == pytest.approx(554.26)
    rc, _, err = run(capsys, "import", str(cam), "--name", "x", "--kind", "hand")
    assert rc == 2 and "kind" in err and "camera" in err


def test_export_roundtrip_and_refuses_overwrite(tmp_path, capsys):
    dest = tmp_path / "out.yaml"
    assert run(capsys, "export", "default_left", str(dest))[0] == 0
    assert load_hand_profile(dest) == load_hand_profile("default_left")
    rc, _, err = run(capsys, "export", "default_right", str(dest))
    assert rc == 2 and "already exists" in err
    assert load_hand_profile(dest).hand == "left"
    assert run(capsys, "export", "default_right", str(dest), "--force")[0] == 0
    assert load_hand_profile(dest).hand == "right"
    rc, _, err = run(capsys, "export", "default_right", str(tmp_path))
    assert rc == 2 and "directory" in err


def test_show_prints_yaml(capsys):
    rc, out, _ = run(capsys, "show", "default_right")
    assert rc == 0
    doc = yaml.safe_load(out)
    assert doc["name"] == "default_right" and doc["kind"] == "hand"
    rc, out, _ = run(capsys, "show", "webcam_640x480")
    assert rc == 0 and yaml.safe_load(out)["intrinsics"]["fx"] == pytest.approx(554.26)
    rc, _, err = run(capsys, "show", "webcam_640x480", "--kind", "hand")
    assert rc == 2 and "webcam_640x480" in err


def test_use_list_and_current(capsys):
    store = ProfileStore()
    assert store.current().hand == DEFAULT_SELECTION["hand"]
    assert run(capsys, "create", "dana", "--hand-length", "180", "--hand-breadth", "80", "--hand", "left")[0] == 0
    rc, _, err = run(capsys, "use", "nobody")
    assert rc == 2 and "nobody" in err
    rc, _, err = run(capsys, "use", "webcam_640x480")  # a camera is not a hand
    assert rc == 2
    assert not store.current_file.exists()
    assert run(capsys, "use", "dana", "--camera", "webcam_640x480")[0] == 0
    assert store.current().hand == "dana" and store.current().camera == "webcam_640x480"
    rc, out, _ = run(capsys, "list")
    assert rc == 0
    lines = out.splitlines()
    cur = [ln for ln in lines if ln.lstrip().startswith("*")]
    assert len(cur) == 2 and "dana" in cur[0] and "webcam_640x480" in cur[1]
    assert any("default_right" in ln and "built-in" in ln and not ln.lstrip().startswith("*") for ln in lines)
    rc, out, _ = run(capsys, "list", "--kind", "camera")
    assert "dana" not in out and "webcam_640x480" in out
    # use with only --camera keeps the hand
    assert run(capsys, "use", "--camera", "webcam_640x480")[0] == 0
    assert store.current().hand == "dana"
    assert run(capsys, "use")[0] == 2


def test_corrupt_current_file(capsys):
    store = ProfileStore()
    store.root.mkdir(parents=True, exist_ok=True)
    store.current_file.write_text("hand: [oops\n")
    rc, _, err = run(capsys, "list")
    assert rc == 2 and "current.yaml" in err
    store.current_file.write_text("hand: ../../x\n")
    with pytest.raises(ProfileError, match="hand"):
        store.current()
    assert run(capsys, "use", "default_left")[0] == 0  # `use` repairs it
    assert store.current().hand == "default_left"


def test_delete(capsys):
    store = ProfileStore()
    rc, _, err = run(capsys, "delete", "default_right")
    assert rc == 2 and "built-in" in err
    assert run(capsys, "create", "eve", "--hand-length", "180", "--hand-breadth", "80")[0] == 0
    assert run(capsys, "use", "eve")[0] == 0
    rc, _, err = run(capsys, "delete", "eve")
    assert rc == 2 and "current" in err and "--force" in err
    assert store.user_path("eve", "hand").exists()
    tables = store.table_dir("eve")
    tables.mkdir(parents=True)
    (tables / "tables.yaml").write_text("x: 1\n")
    assert run(capsys, "delete", "eve", "--force", "--with-tables")[0] == 0
    assert not store.user_path("eve", "hand").exists() and not tables.exists()
    assert store.current().hand == DEFAULT_SELECTION["hand"]
    rc, _, err = run(capsys, "delete", "eve")
    assert rc == 2 and "no such profile" in err
    # not current: deleted without asking; the built-in of the same name comes back into view
    assert run(capsys, "create", "default_left", "--hand-length", "150", "--hand-breadth", "70", "--hand", "left",
               "--force")[0] == 0
    assert load_hand_profile("default_left").anthropometry.hand_length_mm == 150.0
    assert run(capsys, "delete", "default_left")[0] == 0
    assert load_hand_profile("default_left").anthropometry.hand_length_mm == 187.0


def test_same_name_hand_and_camera(tmp_path, capsys):
    cam = tmp_path / "c.yaml"
    ProfileStore().export("webcam_640x480", cam)
    assert run(capsys, "import", str(cam), "--name", "desk")[0] == 0
    assert run(capsys, "create", "desk", "--hand-length", "180", "--hand-breadth", "80")[0] == 0
    rc, _, err = run(capsys, "delete", "desk")
    assert rc == 2 and "--kind" in err
    assert run(capsys, "delete", "desk", "--kind", "camera")[0] == 0
    assert ProfileStore().user_path("desk", "hand").exists()


@pytest.mark.skipif(not hasattr(os, "symlink"), reason="no symlinks on this platform")
def test_refuses_to_write_through_symlink(tmp_path, capsys):
    store = ProfileStore()
    store.kind_dir("hand").mkdir(parents=True)
    outside = tmp_path / "outside.yaml"
    outside.write_text("precious\n")
    os.symlink(outside, store.user_path("link", "hand"))
    rc, _, err = run(capsys, "create", "link", "--hand-length", "180", "--hand-breadth", "80", "--force")
    assert rc == 2 and "symbolic link" in err
    assert outside.read_text() == "precious\n"


def test_stale_temp_files_are_swept(capsys):
    store = ProfileStore()
    d = store.kind_dir("hand")
    d.mkdir(parents=True)
    old, fresh = d / ".x.yaml.abc.tmp", d / ".y.yaml.def.tmp"
    old.write_text("partial")
    fresh.write_text("partial")
    os.utime(old, (0, 0))
    assert run(capsys, "create", "fred", "--hand-length", "180", "--hand-breadth", "80")[0] == 0
    assert not old.exists() and fresh.exists()  # a fresh one may belong to a writer still running
    assert [e.name for e in store.entries("hand") if e.origin == "user"] == ["fred"]


def test_import_rebases_the_table_path(tmp_path, capsys):
    src_dir = tmp_path / "elsewhere"
    (src_dir / "tables" / "t1").mkdir(parents=True)
    doc = yaml.safe_load(Path(resolve("default_right")).read_text())
    doc["tables"] = "tables/t1"
    (src_dir / "p.yaml").write_text(yaml.safe_dump(doc))
    doc["tables"] = "tables/gone"
    (src_dir / "q.yaml").write_text(yaml.safe_dump(doc))
    assert run(capsys, "import", str(src_dir / "p.yaml"), "--name", "withtables")[0] == 0
    assert load_hand_profile("withtables").tables == str((src_dir / "tables" / "t1").resolve())
    assert run(capsys, "import", str(src_dir / "q.yaml"), "--name", "without")[0] == 0
    assert load_hand_profile("without").tables is None


def test_profiles_and_motions_resolve_names_and_paths_with_their_own_messages(tmp_path, monkeypatch):
    home = tmp_path / "home"
    monkeypatch.setenv("GLOVEDRV_HOME", str(home))
    (home / "hands").mkdir(parents=True)
    (home / "motions").mkdir()
    (home / "hands" / "mine.yaml").write_text("x: 1\n")
    (home / "motions" / "wave2.yaml").write_text("x: 1\n")
    assert resolve("mine") == home / "hands" / "mine.yaml"
    assert resolve_motion("wave2") == home / "motions" / "wave2.yaml"
    assert resolve("default_right").name == "default_right.yaml"  # the built-ins after the user's store
    folder = tmp_path / "dir.yaml"
    folder.mkdir()
    assert resolve(folder) == folder  # a profile path only has to exist (its loader names a folder)
    cases = [(lambda: resolve(tmp_path / "gone.yaml"), "file not found"),
             (lambda: resolve("nope"), "no profile named 'nope'"),
             (lambda: resolve("bad name!"), "invalid profile name"),
             (lambda: resolve_motion(folder), "motion file not found"),  # a motion path must be a file
             (lambda: resolve_motion("nope"), "no motion named 'nope' (built-ins: "),
             (lambda: resolve_motion("bad name!"), "not a motion name")]
    for call, msg in cases:
        with pytest.raises(ProfileError, match=re.escape(msg)):
            call()
    outside = tmp_path / "outside.yaml"
    outside.write_text("x: 1\n")
    (home / "hands" / "link.yaml").symlink_to(outside)
    with pytest.raises(ProfileError, match="symbolic link out of"):
        resolve("link")
