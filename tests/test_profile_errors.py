"""Bad profile input: each case is one ProfileError naming the file and the key,
and the CLI prints it on one line with exit status 2."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from glovedrv.cli.main import main
from glovedrv.errors import ProfileError
from glovedrv.profile.io import builtin_profiles_dir, load_camera_profile, load_hand_profile


def _builtin(name: str) -> dict:
    return yaml.safe_load((builtin_profiles_dir() / f"{name}.yaml").read_text())


HAND = _builtin("default_right")
CAMERA = _builtin("webcam_640x480")


def _set(doc: dict, dotted: str, value) -> dict:
    d = copy.deepcopy(doc)
    *parents, last = dotted.split(".")
    cur = d
    for p in parents:
        cur = cur[p]
    cur[last] = value
    return d


def _drop(doc: dict, dotted: str) -> dict:
    d = copy.deepcopy(doc)
    *parents, last = dotted.split(".")
    cur = d
    for p in parents:
        cur = cur[p]
    del cur[last]
    return d


# (case id, document, expected key (prefix), a word the message must contain)
HAND_CASES = [
    ("unknown_key", _set(HAND, "fingers.index.lengths_mm.proximall", 40.0),
     "fingers.index.lengths_mm.proximall", "unknown key"),
    ("unknown_top_key", _set(HAND, "colour", "red"), "colour", "unknown key"),
    ("missing_field", _drop(HAND, "fingers.ring.radii_mm"), "fingers.ring.radii_mm", "missing"),
    ("missing_top_field", _drop(HAND, "palm"), "palm", "missing"),
    ("negative_length", _set(HAND, "fingers.index.lengths_mm.proximal", -3.0),
     "fingers.index.lengths_mm.proximal", "greater than 0"),
    ("zero_radius", _set(HAND, "fingers.thumb.radii_mm.distal", 0), "fingers.thumb.radii_mm.distal", "greater"),
    ("range_min_gt_max", _set(HAND, "limits_deg.index.pip", [100.0, 0.0]), "limits_deg.index", "pip: min 100"),
    ("wrong_type", _set(HAND, "palm.thickness_mm", "thick"), "palm.thickness_mm", "number"),
    ("wrong_type_list", _set(HAND, "fingers.middle.base_mm", [1.0, 2.0]), "fingers.middle.base_mm", "3 items"),
    ("wrong_hand", _set(HAND, "hand", "both"), "hand", "right"),
    ("bad_color", _set(HAND, "markers.tips.index.color_bgr", [0, 300, 0]), "markers.tips.index.color_bgr", "255"),
    ("nan_base", _set(HAND, "fingers.little.base_mm", [float("nan"), 1.0, 2.0]), "fingers.little.base_mm", "finite"),
    ("camera_as_hand", CAMERA, "kind", "hand"),
]

CAMERA_CASES = [
    ("negative_fx", _set(CAMERA, "intrinsics.fx", -500.0), "intrinsics.fx", "greater than 0"),
    ("unknown_key", _set(CAMERA, "intrinsics.skew", 0.0), "intrinsics.skew", "unknown key"),
    ("missing_field", _drop(CAMERA, "intrinsics"), "intrinsics", "missing"),
    ("wrong_type", _set(CAMERA, "resolution", "640x480"), "resolution", "list"),
    ("zero_width", _set(CAMERA, "resolution", [0, 480]), "resolution[0]", "greater than or equal to 16"),
]


def _write(tmp_path: Path, doc, name="p.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc) if not isinstance(doc, str) else doc)
    return p


def _one_line_cli_error(capsys, argv: list[str]) -> str:
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2, (rc, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("case,doc,key,word", HAND_CASES, ids=[c[0] for c in HAND_CASES])
def test_bad_hand_profile_names_file_and_key(tmp_path, capsys, case, doc, key, word):
    p = _write(tmp_path, doc)
    with pytest.raises(ProfileError) as ei:
        load_hand_profile(p)
    e = ei.value
    assert e.path == str(p)
    assert e.key is not None and e.key.startswith(key), e.key
    msg = str(e)
    assert "\n" not in msg and str(p) in msg and word in msg, msg
    line = _one_line_cli_error(capsys, ["profile", "validate", str(p), "--kind", "hand"])
    assert str(p) in line and key in line and line.startswith("glovedrv profile: ")


@pytest.mark.parametrize("case,doc,key,word", CAMERA_CASES, ids=[c[0] for c in CAMERA_CASES])
def test_bad_camera_profile_names_file_and_key(tmp_path, capsys, case, doc, key, word):
    p = _write(tmp_path, doc)
    with pytest.raises(ProfileError) as ei:
        load_camera_profile(p)
    assert ei.value.path == str(p) and ei.value.key is not None and ei.value.key.startswith(key)
    assert word in str(ei.value), str(ei.value)
    line = _one_line_cli_error(capsys, ["profile", "validate", str(p)])  # kind taken from the file
    assert str(p) in line and key in line


@pytest.mark.parametrize("text,word", [
    ("name: x\nfingers: [unclosed\n", "invalid YAML"),
    ("name: x\n  bad: indent\n", "invalid YAML"),
    ("\t- tab\n:", "invalid YAML"),
    ("", "empty"),
    ("# only a comment\n", "empty"),
    ("- a\n- list\n", "mapping"),
    ("just a string\n", "mapping"),
    ("!!python/object/apply:os.system ['echo pwned']\n", "invalid YAML"),  # safe_load refuses tags
])
def test_unparsable_files(tmp_path, capsys, text, word):
    p = _write(tmp_path, text)
    with pytest.raises(ProfileError) as ei:
        load_hand_profile(p)
    assert ei.value.path == str(p) and word in str(ei.value), str(ei.value)
    line = _one_line_cli_error(capsys, ["profile", "validate", str(p)])
    assert str(p) in line and word in line


def test_binary_and_missing_files(tmp_path, capsys):
    b = tmp_path / "bin.yaml"
    b.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ProfileError, match="UTF-8"):
        load_hand_profile(b)
    line = _one_line_cli_error(capsys, ["profile", "validate", str(tmp_path / "nope.yaml")])
    assert "nope.yaml" in line and "not found" in line
    line = _one_line_cli_error(capsys, ["profile", "validate", "no_such_profile"])
    assert "no_such_profile" in line


def test_valid_files_pass(tmp_path, capsys):
    for name in ("default_right", "default_left", "webcam_640x480"):
        assert main(["profile", "validate", name]) == 0
        assert "valid" in capsys.readouterr().out
    p = _write(tmp_path, HAND)
    assert main(["profile", "validate", str(p)]) == 0
    assert str(p) in capsys.readouterr().out
