"""Table generation by rendering: repeatable, independent of the worker count, and meaningful."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.estimation import tablegen
from glovedrv.estimation.tablegen import GenerationSettings, bin_tables, build_table_set, sample_poses
from glovedrv.limits import clamp
from glovedrv.pose import WristPose
from glovedrv.synergy import grasp_pose

SMALL = GenerationSettings(poses=2400, thumb_keys_deg=(0.0, 115.0, 230.0), tilt_keys_deg=(-30.0, 30.0),
                           roll_keys_deg=(), area_cells=8, perimeter_cells=8, aspect_step=0.4)


@pytest.fixture(scope="module")
def built(hand, camera):
    return build_table_set(hand, camera, SMALL, workers=1)


def test_sampled_poses_are_within_limits_and_cover_the_thumb_range(hand):
    a, wr = sample_poses(hand, 2000, np.random.default_rng(0), GenerationSettings())
    assert np.allclose(clamp(a, hand), a) and len(wr) == 2000
    t = a[:, 0, 0] + a[:, 0, 2] + a[:, 0, 3]
    assert t.min() < 10 and t.max() > 220
    tilts = np.array([w.rotation_deg for w in wr])
    assert np.abs(tilts[:, :2]).max() <= 30.0 + 1e-9


def test_build_is_repeatable_and_worker_independent(hand, camera, built):
    ts, rep, samples = built
    assert rep.poses == 2400 and rep.valid > 2300
    ts2, _, samples2 = build_table_set(hand, camera, SMALL, workers=2)
    assert np.array_equal(samples, samples2, equal_nan=True)
    for k in ts.stacks:
        assert np.array_equal(ts.stacks[k].values, ts2.stacks[k].values)
    ts3, _, samples3 = build_table_set(hand, camera, GenerationSettings(**{**SMALL.__dict__, "seed": 5}), workers=1)
    assert not np.array_equal(samples, samples3, equal_nan=True)
    assert ts.meta.generated["seed"] == 0 and ts.meta.generated["poses"] == 2400
    assert ts.total_flexion.key_axes == ("thumb_total_deg", "pitch_deg")


def test_tables_read_flexion_back_from_silhouettes(hand, camera, built):
    """An open hand's silhouette must read as less flexed than a fist's, at the same thumb angle."""
    from glovedrv.features.silhouette import silhouette_features
    from glovedrv.render import SyntheticCamera

    ts = built[0]
    sc = SyntheticCamera(hand, camera)
    lens = sc.lens_for(SMALL.size)
    w = WristPose((0.0, 0.0, 350.0), (0.0, 0.0, 0.0))
    out = []
    for pip in (5.0, 95.0):
        a = grasp_pose(hand, pip, 40.0)
        m = sc.render_silhouette(a, w, SMALL.size)
        f = silhouette_features(m, w.rotation_matrix(), w.position_mm, [0, 0, 0], lens.fx, lens.fy, lens.cx, lens.cy)
        tf, conf = ts.total_flexion.lookup1(f.area_mm2, f.perimeter_mm, 40.0 + 2.33 * 25, 0.0)
        out.append(tf)
        assert 0.0 < conf <= 1.0
    assert out[0] < 120 and out[1] > 250


def test_binning_weights_and_medians(monkeypatch):
    monkeypatch.setattr(tablegen, "MIN_TABLE_SAMPLES", 1)
    s = GenerationSettings(area_cells=2, perimeter_cells=2, coverage=(0.0, 100.0), cell_statistic="mean")
    area = np.array([0.0, 0.0, 10.0, 10.0, 0.0, 10.0])
    per = np.array([0.0, 0.0, 0.0, 10.0, 10.0, 10.0])
    key = np.array([0.0, 0.0, 10.0, 10.0, 5.0, 5.0])  # key 5 splits half-half into keys 0 and 10
    val = np.array([1.0, 3.0, 5.0, 7.0, 9.0, 11.0])
    st = bin_tables("total_flexion", area, per, [key], ("thumb_total_deg",), [np.array([0.0, 10.0])], val, s)
    assert st.values[0, 0, 0] == pytest.approx(2.0)  # mean of 1 and 3
    assert st.counts[0, 0, 1] == pytest.approx(0.5)  # the half-weighted sample at key 5
    s_med = GenerationSettings(**{**s.__dict__, "cell_statistic": "median"})
    v = np.array([1.0, 2.0, 100.0])
    med = tablegen._weighted_medians(np.zeros(3, np.intp), v, np.ones(3), 2)
    assert med[0] == 2.0 and med[1] == 0.0
    assert s_med.cell_statistic == "median"
