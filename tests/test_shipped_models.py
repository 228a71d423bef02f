"""The posture models shipped for the built-in profiles: current with the code, loaded instead of built, and a
stale one is never used.

When the first test fails, the renderer, the silhouette features, the posture library or a built-in profile
changed since the models were built: rebuild them with ``python tools/build_models.py`` (about a minute).
"""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.temporal import posture_model as pm
from glovedrv.temporal import posture_shipped as ps

N, SEED = 200, 3  # a small library: built in a second


@pytest.fixture(scope="module")
def small():
    hand, cam = load_hand_profile("default_right"), load_camera_profile("webcam_640x480")
    return hand, cam, pm.build_posture_model(hand, cam, n=N, seed=SEED)


@pytest.mark.parametrize("name", ["default_right", "default_left"])
def test_the_shipped_models_fingerprints_match_the_code(name):
    prof = load_hand_profile(name)
    key = ps.geometry_key_default(prof)
    meta = ps.read_meta(ps.shipped_dir() / name)
    assert meta is not None, f"no shipped posture model for {name}: run python tools/build_models.py"
    assert meta["geometry"] == key and meta["fingerprint"] == ps.fingerprint(prof, key), \
        f"the shipped posture model of {name} was built from other code: run python tools/build_models.py"
    assert ps.find_shipped_meta(prof, key) == ps.shipped_dir() / name
    assert pm.is_cached(prof, cache_dir="/nonexistent")  # loaded, never built, on a fresh machine


def test_the_shipped_form_keeps_the_model_within_its_quantisation(small, tmp_path):
    hand, _, model = small
    ps.save_shipped(model, hand, tmp_path / "m")
    back = ps.load_shipped_dir(tmp_path / "m")
    assert back.angles_deg.dtype == np.float64 and back.angles_deg.shape == model.angles_deg.shape
    assert np.abs(back.angles_deg - model.angles_deg).max() <= ps.ANGLE_STEP_DEG / 2 + 1e-12
    np.testing.assert_allclose(back.features, model.features, rtol=1e-6, atol=0)
    np.testing.assert_array_equal(back.hidden_p, model.hidden_p)
    assert back.geometry == model.geometry


def test_a_shipped_model_is_loaded_instead_of_built(small, tmp_path, monkeypatch):
    hand, cam, model = small
    ps.save_shipped(model, hand, tmp_path / "ship" / "default_right")
    monkeypatch.setattr(ps, "shipped_dir", lambda: tmp_path / "ship")
    monkeypatch.setattr(pm, "build_posture_model", lambda *a, **k: pytest.fail("built although shipped"))
    cache = tmp_path / "cache"
    assert pm.is_cached(hand, n=N, seed=SEED, cache_dir=cache)
    got = pm.posture_model_for(hand, cam, n=N, seed=SEED, cache_dir=cache)
    assert np.abs(got.angles_deg - model.angles_deg).max() <= ps.ANGLE_STEP_DEG / 2 + 1e-12
    assert not cache.exists()  # nothing built, nothing cached


def test_a_stale_shipped_model_is_not_used_and_the_log_says_why(small, tmp_path, monkeypatch, caplog):
    hand, cam, model = small
    d = ps.save_shipped(model, hand, tmp_path / "ship" / "default_right")
    meta = json.loads((d / "model.json").read_text())
    meta["fingerprint"] = "0" * 16  # built from other code
    (d / "model.json").write_text(json.dumps(meta))
    monkeypatch.setattr(ps, "shipped_dir", lambda: tmp_path / "ship")
    with caplog.at_level(logging.WARNING, logger="glovedrv.temporal.posture_shipped"):
        assert ps.find_shipped(hand, model.geometry) is None
        assert not pm.is_cached(hand, n=N, seed=SEED, cache_dir=tmp_path / "cache")
    assert "built from other code" in caplog.text and "tools/build_models.py" in caplog.text
    built = pm.posture_model_for(hand, cam, n=N, seed=SEED, cache_dir=tmp_path / "cache")  # falls back: builds
    np.testing.assert_array_equal(built.angles_deg, model.angles_deg)
    assert list((tmp_path / "cache").glob("*.npz"))


def test_the_fingerprint_follows_the_build_code_and_the_profile(monkeypatch):
    hand = load_hand_profile("default_right")
    key = ps.geometry_key_default(hand)
    before = ps.fingerprint(hand, key)
    assert ps.fingerprint(load_hand_profile("default_left")) != before
    real = ps._source
    monkeypatch.setattr(ps, "_source", lambda rel: real(rel) + (b"# edited" if rel.endswith("silhouette.py") else b""))
    ps._code_digest.cache_clear()
    try:
        assert ps.fingerprint(hand, key) != before
    finally:
        monkeypatch.undo()
        ps._code_digest.cache_clear()
    assert ps.fingerprint(hand, key) == before


def test_a_build_reports_its_progress_while_it_runs(tmp_path):
    hand, cam = load_hand_profile("default_right"), load_camera_profile("webcam_640x480")
    seen: list[list[dict]] = []
    pm.posture_model_for(hand, cam, n=N, seed=SEED + 1, cache_dir=tmp_path,
                         progress=lambda k: seen.append(pm.builds_in_progress()))
    assert seen and all(len(s) == 1 and s[0]["profile"] == hand.name and s[0]["total"] == N for s in seen)
    assert [s[0]["done"] for s in seen][-1] == N and seen[0][0]["done"] > 0
    assert pm.builds_in_progress() == []  # over: nothing left in status
