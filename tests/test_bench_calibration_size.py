"""The online hand size read-out (glovedrv.bench.calibration_size): how fast and how close it reads a hand."""

from __future__ import annotations

import math

import pytest
from test_estimation_handsize import CAM, PROF, WRIST, _features, _hand, _open

from glovedrv.bench.calibration_size import finger_ratios, track
from glovedrv.pose import WristPose


def test_track_follows_a_larger_hand_from_its_first_frames():
    hand = _hand(1.1)
    feats = [_features(hand, _open(), WristPose((WRIST.position_mm[0] + i, *WRIST.position_mm[1:]),
                                                WRIST.rotation_deg), seq=i) for i in range(12)]
    t = track(feats, PROF, CAM)
    assert t.first_frame is not None and t.first_frame <= 3, t
    assert t.at(0) == 1.0 and t.at(10**9) == pytest.approx(1.1, abs=0.02), t.estimates
    assert t.applied == t.at(10**9)  # outside the dead band: applied as read
    assert all(e == pytest.approx(1.1, abs=0.02) for e in t.envelopes), t.envelopes
    assert finger_ratios(hand, PROF) == pytest.approx([1.1] * 4, abs=1e-3)


def test_track_without_visible_tips_keeps_the_profile():
    hidden = [f.__class__(f.seq, f.timestamp_ns, f.image_size, f.marker, f.tips_px, f.tip_visible & False, None)
              for f in (_features(_hand(1.1), _open(), seq=i) for i in range(5))]
    t = track(hidden, PROF, CAM)
    assert t.first_frame is None and t.applied == 1.0 and all(math.isnan(e) for e in t.envelopes)
