"""The fist prior of the total-flexion tables: rendered in addition, merged only into saturated cells."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from glovedrv.estimation import tablegen as tg
from glovedrv.estimation.tablegen import GenerationSettings, bin_samples, sample_fist_poses, saturation_flexion_pt
from glovedrv.joints import DIP, MP_FLEX, PIP
from glovedrv.limits import clamp
from glovedrv.synergy import grasp_pose, total_flexion_pt

S = GenerationSettings(tilt_keys_deg=(), roll_keys_deg=(), thumb_keys_deg=(0.0, 100.0, 200.0), area_cells=8,
                       perimeter_cells=8)


def test_fist_poses_are_clenched_at_the_limits_with_dip_on_its_synergy(hand):
    a, wrists = sample_fist_poses(hand, 3000, np.random.default_rng(1), GenerationSettings())
    assert len(wrists) == 3000 and np.allclose(clamp(a, hand), a)
    f = a[:, 1:]
    lim = hand.limits_deg.index
    assert np.all(f[..., PIP] <= lim.pip[1]) and np.median(lim.pip[1] - f[..., PIP]) < 4.0
    assert np.median(lim.mp_flex[1] - f[..., MP_FLEX]) < 4.0
    ratio = f[..., DIP] / f[..., PIP]
    assert abs(np.median(ratio) - hand.synergies.dip_per_pip) < 0.03  # on the synergy, not pressed past it
    t = total_flexion_pt(a, hand)
    assert np.quantile(t, 0.05) > saturation_flexion_pt(hand, GenerationSettings())


def test_saturation_flexion_is_the_four_fingers_at_pip_80_on_the_synergies(hand):
    s = GenerationSettings()
    want = float(total_flexion_pt(grasp_pose(hand, np.full(4, 80.0), 0.0)[None], hand)[0])
    assert saturation_flexion_pt(hand, s) == pytest.approx(want)
    assert saturation_flexion_pt(hand, replace(s, saturation_pip_deg=60.0)) < want


def synthetic_samples(n, rng, fist=False):
    """Rows in SAMPLE_COLUMNS order: TF falls with area; above TF 330 the area stops changing (saturation)."""
    tf = rng.uniform(360, 400, n) if fist else rng.uniform(0, 400, n)
    area = 12000.0 - 12.0 * np.minimum(tf, 330.0) + rng.normal(0, 30, n)
    per = 500.0 - 0.4 * np.minimum(tf, 330.0) + rng.normal(0, 2, n)
    out = np.zeros((n, len(tg.SAMPLE_COLUMNS)))
    out[:, 0], out[:, 1], out[:, 2] = area, per, rng.uniform(1.0, 2.0, n)
    out[:, 3], out[:, 4] = rng.uniform(0, 200, n), tf
    out[:, 8], out[:, tg.PRIOR_COLUMN] = 350.0, float(fist)
    return out


def test_fist_samples_change_only_saturated_total_flexion_cells(hand):
    rng = np.random.default_rng(2)
    base = synthetic_samples(20000, rng)
    fist = synthetic_samples(2000, rng, fist=True)
    plain = bin_samples(base, S, hand)
    both = bin_samples(np.concatenate([base, fist]), S, hand)
    assert np.array_equal(plain["thumb_total"].values, both["thumb_total"].values)  # the thumb tables: untouched
    p, b = plain["total_flexion"], both["total_flexion"]
    assert np.array_equal(p.area, b.area) and np.array_equal(p.perimeter, b.perimeter)  # axes: the grasp prior's
    changed = p.values != b.values
    assert changed.any()
    sat = saturation_flexion_pt(hand, S)
    assert np.all(p.values[changed] >= sat - 1e-9)  # only where the grasp prior already says "past saturation"
    assert np.all(b.values[changed] >= p.values[changed])  # ... and there toward the clenched fist
    assert np.all(b.counts >= p.counts)
    # without the prior column (old sample arrays) everything is grasp prior
    legacy = bin_samples(base[:, : tg.PRIOR_COLUMN], S, hand)
    assert np.array_equal(legacy["total_flexion"].values, p.values)
    with pytest.raises(ValueError, match="profile"):
        bin_samples(np.concatenate([base, fist]), S)


def test_render_samples_adds_the_fist_poses_and_reports_progress_in_poses(hand, camera):
    s = replace(GenerationSettings(poses=1000, fist_prior_frac=0.2, size=(160, 120)))
    assert s.fist_poses == 200
    seen = []
    sm = tg.render_samples(hand, camera, s, workers=1, progress=seen.append)
    assert sm.shape == (1200, len(tg.SAMPLE_COLUMNS))
    assert np.array_equal(sm[:, tg.PRIOR_COLUMN], np.r_[np.zeros(1000), np.ones(200)])
    assert sum(seen) == s.poses
    ok = np.isfinite(sm[:, 4])
    assert np.median(sm[1000:, 4][ok[1000:]]) > np.median(sm[:1000, 4][ok[:1000]]) + 100  # clenched
    off = tg.render_samples(hand, camera, replace(s, fist_prior_frac=0.0, poses=1000), workers=1)
    assert np.array_equal(off, sm[:1000], equal_nan=True)  # the grasp-prior poses do not depend on the prior


@pytest.mark.parametrize("name", ["default_right", "default_left"])
def test_shipped_tables_are_built_with_the_fist_prior_of_the_current_defaults(name):
    from glovedrv.estimation.tables import find_tables
    from glovedrv.profile.io import load_hand_profile

    gen = find_tables(load_hand_profile(name)).meta.generated
    d = GenerationSettings()
    for key in ("fist_prior_frac", "saturation_pip_deg", "saturation_quantile"):
        assert gen["settings"][key] == getattr(d, key), f"rebuild the shipped tables: {key} changed"
    assert gen["fist_prior_poses"] > 0.9 * d.fist_poses
