"""The pose -> OpenXR XR_EXT_hand_tracking joint map (docs/opengloves.md)."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.sinks.openxr import OPENXR_JOINTS, openxr_joint_dict, openxr_joint_positions_mm


def test_names_follow_the_xr_hand_joint_enum():
    idx = {n: i for i, n in enumerate(OPENXR_JOINTS)}
    assert idx["XR_HAND_JOINT_PALM_EXT"] == 0 and idx["XR_HAND_JOINT_WRIST_EXT"] == 1
    assert idx["XR_HAND_JOINT_THUMB_METACARPAL_EXT"] == 2 and idx["XR_HAND_JOINT_THUMB_TIP_EXT"] == 5
    assert idx["XR_HAND_JOINT_INDEX_METACARPAL_EXT"] == 6 and idx["XR_HAND_JOINT_MIDDLE_PROXIMAL_EXT"] == 12
    assert idx["XR_HAND_JOINT_RING_INTERMEDIATE_EXT"] == 18 and idx["XR_HAND_JOINT_LITTLE_TIP_EXT"] == 25


def test_positions_follow_the_hand_model(hand, left_hand):
    a = np.zeros((5, 4))
    a[1] = [30.0, 0.0, 40.0, 26.7]
    p = openxr_joint_dict(a, hand)
    seg = hand.fingers.index.lengths_mm
    d = np.linalg.norm(np.subtract(p["XR_HAND_JOINT_INDEX_PROXIMAL_EXT"], p["XR_HAND_JOINT_INDEX_INTERMEDIATE_EXT"]))
    assert d == pytest.approx(seg.proximal, abs=1e-3)
    d = np.linalg.norm(np.subtract(p["XR_HAND_JOINT_INDEX_DISTAL_EXT"], p["XR_HAND_JOINT_INDEX_TIP_EXT"]))
    assert d == pytest.approx(seg.distal, abs=1e-3)
    wrist, palm = np.array(p["XR_HAND_JOINT_WRIST_EXT"]), np.array(p["XR_HAND_JOINT_PALM_EXT"])
    mid_mp = np.array(p["XR_HAND_JOINT_MIDDLE_PROXIMAL_EXT"])
    assert wrist[1] < palm[1] < mid_mp[1]
    # flexing the index moves its tip toward the palm side (-z: +z is out of the back) and not the middle finger
    straight = openxr_joint_dict(np.zeros((5, 4)), hand)
    assert p["XR_HAND_JOINT_INDEX_TIP_EXT"][2] < straight["XR_HAND_JOINT_INDEX_TIP_EXT"][2] - 10
    assert p["XR_HAND_JOINT_MIDDLE_TIP_EXT"] == straight["XR_HAND_JOINT_MIDDLE_TIP_EXT"]
    # left hand: mirror image in x
    pl = openxr_joint_positions_mm(a, left_hand)
    pr = openxr_joint_positions_mm(a, hand)
    assert np.sign(pl[10, 0]) == -np.sign(pr[10, 0])
    batch = openxr_joint_positions_mm(np.stack([a, np.zeros((5, 4))]), hand)
    assert batch.shape == (2, 26, 3)
    np.testing.assert_allclose(batch[0], pr)
