"""Batch estimation waits for every strategy to be ready (posture model), so its output is repeatable."""

from __future__ import annotations

import logging

import numpy as np
import pytest

import glovedrv.temporal.posture as posture_mod
from glovedrv.cli.main import main
from glovedrv.estimation.strategy import FingerAnswer
from glovedrv.hookspecs import ComponentContext
from glovedrv.pipeline import EstimationPipeline, IsolatedStrategy, build_pipeline
from glovedrv.plugins import collect, get_plugin_manager
from glovedrv.temporal.posture import PostureStrategy, build_posture_model


@pytest.fixture(scope="module")
def tiny_model(hand, camera):
    return build_posture_model(hand, camera, n=300, seed=5)


def test_warm_up_loads_the_model_on_the_callers_thread(hand, camera, tiny_model, monkeypatch):
    calls = []

    def fake_model_for(prof, cam, **kw):
        calls.append(prof.name)
        return tiny_model

    monkeypatch.setattr(posture_mod, "posture_model_for", fake_model_for)
    s = PostureStrategy(hand, camera=camera)
    assert s.model is None
    s.warm_up()
    assert s.model is tiny_model and calls == [hand.name] and s._loader is None  # no background thread
    s.warm_up()  # idempotent
    assert calls == [hand.name]


class Warm:
    name = "warm"

    def __init__(self, fail=False):
        self.fail, self.warmed = fail, 0

    def warm_up(self):
        self.warmed += 1
        if self.fail:
            raise RuntimeError("no model here")

    def estimate(self, ctx, fingers):
        return {r: FingerAnswer(np.zeros(4), self.name, 0.5) for r in fingers}

    def reset(self):
        pass


def test_pipeline_warm_up_reaches_wrapped_strategies_and_isolates_failures(hand, camera, caplog):
    registry = collect(get_plugin_manager(load_entrypoints=False))
    pipe = build_pipeline(ComponentContext(hand, camera, {}), registry)
    good, bad = Warm(), Warm(fail=True)
    pipe.strategies["good_one"] = IsolatedStrategy(good, "good_one")
    pipe.strategies["bad_one"] = IsolatedStrategy(bad, "bad_one")
    with caplog.at_level(logging.ERROR, logger="glovedrv.pipeline"):
        pipe.warm_up()
    assert good.warmed == 1 and bad.warmed == 1
    assert any("bad_one" in r.getMessage() and "no model here" in r.getMessage() for r in caplog.records)


def test_estimate_cli_warms_the_pipeline_before_the_first_frame(tmp_path, monkeypatch):
    out = tmp_path / "frames"
    assert main(["render", "--motion", "open_to_fist", "--out", str(out), "--frames", "2", "--fps", "10"]) == 0
    order = []
    real_warm, real_process = EstimationPipeline.warm_up, EstimationPipeline.process
    monkeypatch.setattr(EstimationPipeline, "warm_up", lambda self: (order.append("warm"), real_warm(self))[1])
    monkeypatch.setattr(EstimationPipeline, "process",
                        lambda self, frame, **kw: (order.append("frame"), real_process(self, frame, **kw))[1])
    assert main(["estimate", str(out), "--json"]) == 0
    assert order == ["warm", "frame", "frame"]


def test_model_build_reports_progress_and_the_cache_is_seen(hand, camera, tmp_path):
    from glovedrv.temporal.posture_model import is_cached

    done = []
    m = build_posture_model(hand, camera, n=250, seed=8, chunk=100, progress=done.append)
    assert done == [100, 100, 50] and len(m.angles_deg) > 200
    assert not is_cached(hand, n=250, seed=8, cache_dir=tmp_path)
    posture_mod.posture_model_for(hand, camera, n=250, seed=8, cache_dir=tmp_path)
    assert is_cached(hand, n=250, seed=8, cache_dir=tmp_path)


def test_estimate_cli_shows_a_bar_while_building_the_model(tmp_path, monkeypatch, capsys, tiny_model):
    import glovedrv.temporal.posture_model as pm

    out = tmp_path / "frames"
    assert main(["render", "--motion", "open_to_fist", "--out", str(out), "--frames", "1"]) == 0
    calls = []

    def fake(prof, cam, *, progress=None, **kw):
        calls.append(progress)
        if progress is not None:
            progress(pm.LIBRARY_SIZE)
        return tiny_model

    monkeypatch.setattr(pm, "is_cached", lambda prof, **kw: False)
    monkeypatch.setattr(pm, "posture_model_for", fake)
    monkeypatch.setattr(posture_mod, "posture_model_for", fake)
    capsys.readouterr()
    assert main(["estimate", str(out), "--json"]) == 0
    err = capsys.readouterr().err
    assert "building the posture model" in err and calls and callable(calls[0])
