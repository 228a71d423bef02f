"""The estimation pipeline and `glovedrv estimate`: same code as `run`, isolation of failing parts."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from glovedrv.cli.main import main
from glovedrv.hookspecs import ComponentContext
from glovedrv.joints import FINGERS, JOINTS
from glovedrv.limits import limit_arrays
from glovedrv.pipeline import MAX_STRATEGY_FAILURES, IsolatedStrategy, build_pipeline
from glovedrv.plugins import collect, get_plugin_manager


@pytest.fixture(scope="module")
def registry():
    return collect(get_plugin_manager(load_entrypoints=False))


@pytest.fixture(scope="module")
def frames_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("frames")
    assert main(["render", "--motion", "open_to_fist", "--out", str(out), "--frames", "6", "--fps", "10",
                 "--noise", "2"]) == 0
    return out


def test_estimate_prints_one_json_object_per_frame(frames_dir, capsys, hand):
    assert main(["estimate", "--profile", "default_right", str(frames_dir), "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 6
    lo, hi = limit_arrays(hand)
    for seq, line in enumerate(lines):
        obj = json.loads(line)
        assert obj["seq"] == seq and obj["frame"] == f"{seq:06d}.png"
        for i, f in enumerate(FINGERS):
            vals = [obj["angles_deg"][f][j] for j in JOINTS[f]]
            assert np.all(np.isfinite(vals))
            assert np.all(np.array(vals) >= lo[i] - 1e-6) and np.all(np.array(vals) <= hi[i] + 1e-6)
            st = obj["fingers"][f]
            assert set(st) == {"visible", "source", "confidence"} and 0 <= st["confidence"] <= 1
        assert obj["wrist"] is not None and obj["hand_present"] is True


def test_open_hand_frames_are_estimated_from_visible_tips(frames_dir, capsys):
    main(["estimate", str(frames_dir)])
    first = json.loads(capsys.readouterr().out.splitlines()[0])
    truth = json.loads((frames_dir / "truth.jsonl").read_text().splitlines()[0])
    seen = [f for f in FINGERS if first["fingers"][f]["visible"]]
    assert len(seen) >= 4
    assert all(first["fingers"][f]["source"] == "ik" for f in seen)
    for f in seen:
        if f == "thumb":
            continue
        for j in ("mp_flex", "pip"):
            assert abs(first["angles_deg"][f][j] - truth["angles_deg"][f][j]) < 15, (f, j)


def test_estimate_overlay_writes_one_image_per_frame(frames_dir, tmp_path, capsys):
    assert main(["estimate", str(frames_dir / "000000.png"), "--overlay", str(tmp_path / "ov")]) == 0
    assert (tmp_path / "ov" / "000000.overlay.png").stat().st_size > 1000


def test_estimate_missing_input_is_one_line_exit_2(tmp_path, capsys):
    assert main(["estimate", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0] and "no such file" in err[0]


def test_estimate_unreadable_image_is_skipped_and_counted(tmp_path, capsys):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    assert main(["estimate", str(bad)]) == 2
    assert capsys.readouterr().out == ""


class _Boom:
    name = "boom"

    def __init__(self):
        self.calls = 0

    def estimate(self, ctx, fingers):
        self.calls += 1
        raise RuntimeError("plugin bug")

    def reset(self):
        raise RuntimeError("reset bug")


def test_isolated_strategy_logs_skips_and_disables(caplog):
    inner = _Boom()
    s = IsolatedStrategy(inner, "boom")
    for _ in range(MAX_STRATEGY_FAILURES + 5):
        assert s.estimate(None, [0]) == {}
    assert s.disabled and inner.calls == MAX_STRATEGY_FAILURES
    assert "boom" in caplog.text and "disabled" in caplog.text
    s.reset()  # a failing reset is logged, not raised
    assert "failed to reset" in caplog.text


def test_a_raising_strategy_does_not_stop_the_stream(registry, hand, camera):
    """A third-party strategy that raises on every frame: the others still answer."""
    from glovedrv.render.motion import load_motion

    class Bad:
        name = "ik"  # even replacing a built-in name

        def estimate(self, ctx, fingers):
            raise ValueError("broken")

        def reset(self):
            pass

    strategies = dict(registry.strategies)
    strategies["ik"] = lambda ctx: Bad()
    reg = replace(registry, strategies=strategies)
    ctx = ComponentContext(hand, camera, {})
    pipe = build_pipeline(ctx, reg)
    src = reg.source("synthetic:open_to_fist", ctx)
    src.open()
    try:
        for _ in range(3):
            est = pipe.process(src.read())
            assert np.isfinite(est.angles_deg).all()
            assert all(est.fingers[f].source != "ik" for f in FINGERS)
    finally:
        src.close()
    assert load_motion("open_to_fist").duration_s > 0


def test_front_end_failure_is_no_hand_not_a_crash(registry, hand, camera, caplog):
    class BadFrontEnd:
        name = "bad"

        def extract(self, frame):
            raise RuntimeError("decoder exploded")

        def reset(self):
            pass

    extractors = {"default": lambda ctx: BadFrontEnd()}
    reg = replace(registry, extractors=extractors)
    ctx = ComponentContext(hand, camera, {})
    pipe = build_pipeline(ctx, reg)
    from glovedrv.types import Frame

    est = pipe.process(Frame(image=np.zeros((480, 640, 3), np.uint8), seq=0, timestamp_ns=0))
    assert np.isfinite(est.angles_deg).all()
    assert all(est.fingers[f].source in ("hold", "none") for f in FINGERS)
    assert "decoder exploded" in caplog.text


def test_unknown_extractor_or_no_strategies_is_a_plugin_error(registry, hand, camera):
    from glovedrv.errors import PluginError

    with pytest.raises(PluginError, match="no feature extractor named 'nope'"):
        build_pipeline(ComponentContext(hand, camera, {"extractor": "nope"}), registry)
    empty = replace(registry, strategies={})
    with pytest.raises(PluginError, match="no occlusion strategy"):
        build_pipeline(ComponentContext(hand, camera, {}), empty)


def test_images_source_skips_masks_and_overlays(frames_dir):
    from glovedrv.capture.images import list_images

    names = [p.name for p in list_images(frames_dir)]
    assert names == [f"{i:06d}.png" for i in range(6)]


def test_a_third_party_strategy_under_a_new_name_answers_hidden_fingers(registry, hand, camera):
    """Installing a strategy plugin takes effect without editing a policy: the combiner tries
    strategies it does not know first for hidden fingers."""
    from glovedrv.estimation.strategy import FingerAnswer

    class Mine:
        name = "mine"

        def __init__(self):
            self.asked = []

        def estimate(self, ctx, fingers):
            self.asked.append(tuple(fingers))
            return {r: FingerAnswer(np.full(4, 5.0), "mine", 0.5) for r in fingers if r != 0}

        def reset(self):
            pass

    mine = Mine()
    reg = replace(registry, strategies={**registry.strategies, "mine": lambda ctx: mine})
    ctx = ComponentContext(hand, camera, {})
    pipe = build_pipeline(ctx, reg)
    src = reg.source("synthetic:open_to_fist", ctx)
    src.open()
    try:
        sources = set()
        for _ in range(45):  # the fist closes: tips vanish
            est = pipe.process(src.read())
            sources |= {est.fingers[f].source for f in FINGERS[1:] if not est.fingers[f].visible}
    finally:
        src.close()
    assert mine.asked and "mine" in sources


def test_overlay_shows_the_features_of_the_same_pass(frames_dir, tmp_path, capsys, monkeypatch):
    """--overlay draws what the estimate was made from: the front end runs once per frame, not twice."""
    from glovedrv.features.frontend import FrontEnd

    calls = []
    real = FrontEnd.extract

    def counting(self, frame):
        calls.append(frame.seq)
        return real(self, frame)

    monkeypatch.setattr(FrontEnd, "extract", counting)
    assert main(["estimate", str(frames_dir), "--overlay", str(tmp_path / "ov")]) == 0
    assert calls == list(range(6))
    assert len(list((tmp_path / "ov").glob("*.overlay.png"))) == 6


def test_after_frame_reaches_the_strategies_the_policy_can_call_with_the_history(registry, hand, camera):
    """``process`` runs ``after_frame`` itself unless the caller defers it (the daemon, after sending);
    a registered built-in the policy never calls (``continuation`` under ``best``) gets none."""
    calls = {"mine": [], "continuation": []}

    class Recorder:
        def __init__(self, name):
            self.name = name

        def estimate(self, ctx, fingers):
            return {}

        def reset(self):
            pass

        def after_frame(self, history):
            calls[self.name].append(history[-1].seq)

    reg = replace(registry, strategies={**registry.strategies, "mine": lambda ctx: Recorder("mine"),
                                        "continuation": lambda ctx: Recorder("continuation")})
    ctx = ComponentContext(hand, camera, {"policy": "best"})
    pipe = build_pipeline(ctx, reg)
    src = reg.source("synthetic:open_to_fist", ctx)
    src.open()
    try:
        f0, f1 = src.read(), src.read()
        pipe.process(f0)
        assert calls["mine"] == [f0.seq]
        pipe.process(f1, defer_after_frame=True)
        assert calls["mine"] == [f0.seq]
        pipe.after_frame()
        assert calls["mine"] == [f0.seq, f1.seq]
    finally:
        src.close()
    assert calls["continuation"] == []


def test_a_plugin_policy_is_selected_by_name(registry, hand, camera):
    """glovedrv_register_policies: a CombinerPolicy or a combiner factory, chosen by the ``policy`` setting."""
    from glovedrv.errors import PluginError
    from glovedrv.estimation.strategy import FingerAnswer
    from glovedrv.hookspecs import hookimpl
    from glovedrv.plugins import register_inline
    from glovedrv.temporal.combiner import CombinerPolicy, TemporalCombiner

    class Everything:  # a whole combiner of its own: every finger from "hold"
        def combine(self, ctx, strategies):
            return {r: FingerAnswer(np.full(4, 1.0), "everything", 1.0) for r in range(5)}

        def reset(self):
            pass

    class Policies:
        @hookimpl
        def glovedrv_register_policies(self, register):
            register("ik-only", CombinerPolicy(recent=(), stale=(), fallback=("hold",)))
            register("everything", lambda ctx: Everything())

    pm = get_plugin_manager(load_entrypoints=False)
    register_inline(pm, Policies(), "policies")
    reg = collect(pm)
    assert {"best", "thesis", "tables", "ik-only", "everything"} <= set(reg.policies)
    assert reg.provided_by[("policy", "ik-only")] == "policies"
    pipe = build_pipeline(ComponentContext(hand, camera, {"policy": "ik-only"}), reg)
    assert isinstance(pipe.combiner, TemporalCombiner) and pipe.combiner.policy.stale == ()
    src = reg.source("synthetic:open_to_fist", ComponentContext(hand, camera, {}))
    src.open()
    try:
        frames = [src.read() for _ in range(45)]
    finally:
        src.close()
    hidden = [est.fingers[f].source for est in map(pipe.process, frames) for f in FINGERS
              if not est.fingers[f].visible]
    assert hidden and set(hidden) <= {"hold"}  # no tables, no temporal strategies: hidden fingers are held
    pipe = build_pipeline(ComponentContext(hand, camera, {"policy": "everything"}), reg)
    assert pipe.process(frames[0]).fingers["index"].source == "everything"
    with pytest.raises(PluginError, match="unknown combiner policy 'nope'.*ik-only"):
        build_pipeline(ComponentContext(hand, camera, {"policy": "nope"}), reg)
