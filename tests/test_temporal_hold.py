"""Hand left the frame: hold with decaying confidence, then no hand; never NaN or out of range (property)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from glovedrv.joints import FINGERS
from glovedrv.limits import JointLimits, clamp
from glovedrv.pose import WristPose
from glovedrv.profile.io import load_hand_profile
from glovedrv.temporal.hold import OutputStage, rest_pose
from glovedrv.types import Estimate, FingerState

PROF = load_hand_profile("default_right")
LIM = JointLimits.from_profile(PROF)


def est(seq, t_ns, angles, conf=0.9):
    fingers = {f: FingerState(True, "ik", conf) for f in FINGERS}
    return Estimate(seq, t_ns, "right", np.asarray(angles, dtype=float), WristPose(), fingers)


def within_limits(a):
    return np.all(np.isfinite(a)) and np.allclose(LIM.clamp(a), a) and np.allclose(clamp(a, PROF), a)


def test_hold_then_no_hand():
    stage = OutputStage(PROF, filtering=False)
    pose = clamp(np.full((5, 4), 30.0), PROF)
    out = stage.process(est(0, 0, pose), seq=0, timestamp_ns=0)
    assert out.hand_present and np.allclose(out.angles_deg, pose)
    confs = []
    for k in range(1, 30):
        t_ns = int(k / 30 * 1e9)
        o = stage.process(None, seq=k, timestamp_ns=t_ns)
        assert np.allclose(o.angles_deg, pose) and o.wrist is None
        confs.append(o.fingers["index"].confidence)
        if k / 30 <= PROF.temporal.hold.no_hand_after_s:
            assert o.hand_present and o.fingers["index"].source == "hold"
        else:
            assert not o.hand_present and o.fingers["index"].source == "none"
    assert all(b <= a for a, b in zip(confs, confs[1:], strict=False)) and confs[0] < 0.9 and confs[-1] == 0.0


def test_no_hand_before_any_hand_is_the_rest_pose():
    o = OutputStage(PROF).process(None, seq=0, timestamp_ns=0)
    assert not o.hand_present and np.allclose(o.angles_deg, rest_pose(PROF)) and within_limits(o.angles_deg)


weird = st.one_of(st.floats(-1e6, 1e6), st.just(np.nan), st.just(np.inf), st.just(-np.inf))
frame = st.one_of(st.none(), st.lists(weird, min_size=20, max_size=20))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(frame, st.floats(0.0, 0.8)), min_size=1, max_size=25), st.booleans())
def test_output_is_always_finite_and_within_limits(frames, filtering):
    stage = OutputStage(PROF, filtering=filtering)
    t = 0.0
    for seq, (vals, dt) in enumerate(frames):
        t += dt
        e = None if vals is None else est(seq, int(t * 1e9), np.array(vals).reshape(5, 4), conf=np.nan)
        o = stage.process(e, seq=seq, timestamp_ns=int(t * 1e9))
        assert within_limits(o.angles_deg)
        assert all(0.0 <= s.confidence <= 1.0 for s in o.fingers.values())
        assert set(o.fingers) == set(FINGERS)
