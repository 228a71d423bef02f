"""Schema versions: older files are upgraded in memory (and it is said), newer ones are refused."""

from __future__ import annotations

import logging

import pytest
import yaml

from glovedrv.cli.main import main
from glovedrv.errors import ProfileError
from glovedrv.profile import migrate
from glovedrv.profile.io import builtin_profiles_dir, load_camera_profile, load_hand_profile
from glovedrv.profile.models import SCHEMA_VERSION
from glovedrv.profile.store import ProfileStore


def _doc(name: str) -> dict:
    return yaml.safe_load((builtin_profiles_dir() / f"{name}.yaml").read_text())


def _v0_hand() -> dict:
    d = _doc("default_right")
    d["schema_version"] = 0
    d["limits"] = d.pop("limits_deg")
    d["limits"]["index"]["pip"] = [0.0, 95.0]
    return d


def test_v0_hand_upgraded_in_memory_and_said(tmp_path, caplog):
    p = tmp_path / "old.yaml"
    text = yaml.safe_dump(_v0_hand())
    p.write_text(text)
    with caplog.at_level(logging.WARNING, logger="glovedrv.profile.migrate"):
        prof = load_hand_profile(p)
    assert prof.schema_version == SCHEMA_VERSION
    assert prof.limits_deg.index.pip == [0.0, 95.0]  # the old key's value survived the rename
    assert any(str(p) in r.getMessage() and "upgraded in memory" in r.getMessage() for r in caplog.records)
    assert p.read_text() == text  # the file itself is untouched


def test_v0_camera(tmp_path):
    d = _doc("webcam_640x480")
    d["schema_version"] = 0
    del d["resolution"]
    d["width"], d["height"] = 1280, 720
    p = tmp_path / "cam0.yaml"
    p.write_text(yaml.safe_dump(d))
    cam = load_camera_profile(p)
    assert cam.resolution == [1280, 720] and cam.schema_version == SCHEMA_VERSION


def test_v0_conflicting_keys(tmp_path):
    d = _v0_hand()
    d["limits_deg"] = d["limits"]
    p = tmp_path / "both.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ProfileError) as ei:
        load_hand_profile(p)
    assert ei.value.path == str(p) and ei.value.key == "limits"


def test_import_saves_the_upgraded_form(tmp_path, capsys):
    p = tmp_path / "old.yaml"
    p.write_text(yaml.safe_dump(_v0_hand()))
    assert main(["profile", "validate", str(p)]) == 0
    assert "schema_version 0, upgraded in memory" in capsys.readouterr().out
    assert main(["profile", "import", str(p), "--name", "old"]) == 0
    stored = yaml.safe_load(ProfileStore().user_path("old", "hand").read_text())
    assert stored["schema_version"] == SCHEMA_VERSION and "limits" not in stored


@pytest.mark.parametrize("version", [SCHEMA_VERSION + 1, 99])
def test_newer_version_refused(tmp_path, capsys, version):
    d = _doc("default_right")
    d["schema_version"] = version
    d["new_feature"] = {"x": 1}  # what a newer glovedrv might write: must not be reported as an unknown key
    p = tmp_path / "new.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ProfileError) as ei:
        load_hand_profile(p)
    assert ei.value.key == "schema_version" and "written by a newer glovedrv" in str(ei.value)
    assert main(["profile", "validate", str(p)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "newer glovedrv" in err and str(p) in err
    assert main(["profile", "import", str(p)]) == 2


@pytest.mark.parametrize("bad", ["one", 1.5, True, None, [1]])
def test_bad_version_type(tmp_path, bad):
    d = _doc("default_right")
    d["schema_version"] = bad
    p = tmp_path / "v.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ProfileError) as ei:
        load_hand_profile(p)
    assert ei.value.key == "schema_version" and ei.value.path == str(p)


def test_negative_version(tmp_path):
    d = _doc("default_right")
    d["schema_version"] = -1
    p = tmp_path / "v.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ProfileError, match="older than the oldest"):
        load_hand_profile(p)


def test_chain_of_upgrades(monkeypatch):
    """A future version 2: the registry chains 0 -> 1 -> 2 in order."""
    calls: list[int] = []

    def v1_to_v2(data, kind):
        calls.append(data["schema_version"])
        data["renamed"] = data.pop("limits_deg")
        data["schema_version"] = 2
        return data

    monkeypatch.setattr(migrate, "SCHEMA_VERSION", 2)
    monkeypatch.setitem(migrate.MIGRATIONS, 1, v1_to_v2)
    doc = _v0_hand()
    out, original = migrate.upgrade(doc, kind="hand", path="x.yaml")
    assert original == 0 and out["schema_version"] == 2 and calls == [1]
    assert out["renamed"]["index"]["pip"] == [0.0, 95.0]
    assert doc["schema_version"] == 0 and "limits" in doc  # the caller's document is not modified


def test_registry_gaps_and_bad_steps(monkeypatch):
    monkeypatch.setattr(migrate, "SCHEMA_VERSION", 3)
    monkeypatch.setitem(migrate.MIGRATIONS, 1, lambda d, k: {**d, "schema_version": 2})
    with pytest.raises(ProfileError, match="no upgrade from schema_version 2"):
        migrate.upgrade({"schema_version": 1}, kind="hand", path="x.yaml")
    monkeypatch.setitem(migrate.MIGRATIONS, 2, lambda d, k: {**d, "schema_version": 7})
    with pytest.raises(ProfileError, match="produced 7"):
        migrate.upgrade({"schema_version": 1}, kind="hand", path="x.yaml")
    with pytest.raises(ValueError, match="already registered"):
        migrate.migration(0)(lambda d, k: d)


def test_missing_version_is_current_and_empty_is_an_error(tmp_path):
    d = _doc("default_right")
    del d["schema_version"]
    p = tmp_path / "nov.yaml"
    p.write_text(yaml.safe_dump(d))
    assert load_hand_profile(p).schema_version == SCHEMA_VERSION
    with pytest.raises(ProfileError, match="empty"):
        migrate.upgrade(None, kind="hand", path="e.yaml")
