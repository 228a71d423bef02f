"""The temporal strategies as plugins, and the whole estimator + combiner + output stage never emitting
NaN or out-of-range angles over random feature sequences (hypothesis)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from glovedrv.estimation.strategy import OcclusionStrategy
from glovedrv.hookspecs import ComponentContext
from glovedrv.joints import FINGERS
from glovedrv.limits import JointLimits, clamp
from glovedrv.pipeline import EstimationPipeline, build_strategies
from glovedrv.plugins import collect, get_plugin_manager
from glovedrv.pose import WristPose
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.temporal.combiner import BEST_POLICY, THESIS_POLICY, TemporalCombiner
from glovedrv.temporal.posture import build_posture_model
from glovedrv.types import Features, MarkerPose, SilhouetteFeatures

PROF = load_hand_profile("default_right")
CAM = load_camera_profile("webcam_640x480")
NAMES = ("continuation", "shadow", "continuation_plus", "shadow_plus", "posture")


MODEL = build_posture_model(PROF, CAM, n=200, seed=5)  # tiny: no background build during the tests


def temporal_strategies():
    reg = collect(get_plugin_manager(load_entrypoints=False, strict=True))
    ctx = ComponentContext(PROF, CAM, {"posture_model": MODEL})
    return {n: reg.strategies[n](ctx) for n in NAMES}


def test_plugins_register_the_temporal_strategies():
    built = temporal_strategies()
    for name, s in built.items():
        assert isinstance(s, OcclusionStrategy) and s.name == name
    assert built["shadow_plus"].model.cfg.palm and not built["shadow"].model.cfg.palm
    assert built["continuation_plus"].observed_only and not built["continuation"].observed_only
    assert built["posture"].model is MODEL


finite = st.floats(-1e4, 1e4, allow_nan=False)
frame = st.fixed_dictionaries({
    "marker": st.one_of(st.none(), st.tuples(st.floats(-40, 40), st.floats(-40, 40), st.floats(-40, 40),
                                             st.floats(200, 600))),
    "visible": st.lists(st.booleans(), min_size=5, max_size=5),
    "tips": st.lists(st.tuples(finite, finite), min_size=5, max_size=5),
    "sil": st.one_of(st.none(), st.tuples(st.floats(0, 3e4), st.floats(0, 900), st.floats(0.1, 4.0))),
    "dt": st.floats(0.0, 0.5),
})


def features(seq, t, f):
    m = None
    if f["marker"] is not None:
        r, p, y, z = f["marker"]
        w = WristPose((0.0, 0.0, z), (r, p, y))
        m = MarkerPose(w.rotation_matrix(), np.array(w.position_mm), np.zeros((4, 2)))
    vis = np.array(f["visible"])
    tips = np.where(vis[:, None], np.array(f["tips"], dtype=float), np.nan)
    sil = None
    if f["sil"] is not None:
        a, p, asp = f["sil"]
        sil = SilhouetteFeatures(a, a, a, p, p, p, 0.0, 0.0, asp)
    return Features(seq, int(t * 1e9), (640, 480), m, tips, vis, sil)


@settings(max_examples=25, deadline=None)
@given(st.lists(frame, min_size=1, max_size=30), st.booleans())
def test_random_sequences_never_give_nan_or_out_of_range(frames, best):
    ctx = ComponentContext(PROF, CAM, {"posture_model": MODEL})
    strategies = build_strategies(ctx, collect(get_plugin_manager(load_entrypoints=False)))
    est = EstimationPipeline(ctx, None, strategies, TemporalCombiner(BEST_POLICY if best else THESIS_POLICY),
                             find=False)
    out = est.output
    lim = JointLimits.from_profile(PROF)
    t = 0.0
    for seq, f in enumerate(frames):
        t += f["dt"]
        feat = features(seq, t, f)
        e = est.estimate_features(feat)
        o = out.process(e if feat.marker is not None else None, seq=seq, timestamp_ns=feat.timestamp_ns)
        for a in (e.angles_deg, o.angles_deg):
            assert np.all(np.isfinite(a))
            assert np.allclose(lim.clamp(a), a) and np.allclose(clamp(a, PROF), a)
        assert set(o.fingers) == set(FINGERS) and all(0 <= s.confidence <= 1 for s in o.fingers.values())
