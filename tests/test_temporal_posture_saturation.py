"""The posture prior defers to the table's fist prior where the silhouette is saturated (docs/temporal.md)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.estimation.tablegen import GenerationSettings, saturation_flexion_pt
from glovedrv.estimation.tables import find_tables
from glovedrv.joints import DIP, MP_FLEX, PIP
from glovedrv.kinematics import HandGeometry
from glovedrv.pose import WristPose
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.synergy import grasp_pose, total_flexion_pt
from glovedrv.temporal.posture import PostureModel, PostureStrategy
from glovedrv.types import Features, MarkerPose, SilhouetteFeatures

PROF = load_hand_profile("default_right")
CAM = load_camera_profile("webcam_640x480")
GEOM = HandGeometry.from_profile(PROF)
SAT = saturation_flexion_pt(PROF, GenerationSettings())


def fist_tables(frac: float = 0.1, poses: int = 100) -> SimpleNamespace:
    """Just the metadata a table set built with (or without) the fist prior carries."""
    return SimpleNamespace(meta=SimpleNamespace(generated={
        "fist_prior_poses": poses, "settings": {"fist_prior_frac": frac, "saturation_pip_deg": 80.0}}))


def model_at(pip: float, n: int = 200, seed: int = 0) -> PostureModel:
    """``n`` postures at a common PIP (synergy MP and DIP), features scattered about one silhouette."""
    rng = np.random.default_rng(seed)
    a = grasp_pose(PROF, np.full((n, 4), pip) + rng.normal(0, 2, (n, 4)), rng.uniform(20, 60, n))
    f = np.column_stack([7000 * (1 + rng.normal(0, 0.01, n)), 320 * (1 + rng.normal(0, 0.01, n)),
                         1.3 + rng.normal(0, 0.01, n), rng.normal(0, 2, n), rng.normal(0, 2, n)])
    return PostureModel(a, f, "test")


def ctx(tables) -> EstimationContext:
    w = WristPose((0.0, 0.0, 350.0), (0.0, 0.0, 0.0))
    marker = MarkerPose(w.rotation_matrix(), np.array(w.position_mm), np.zeros((4, 2)))
    sil = SilhouetteFeatures(0, 0, 7000.0, 0, 0, 320.0, 0, 0, 1.3)
    feat = Features(0, 0, (640, 480), marker, np.zeros((5, 2)), np.zeros(5, bool), sil)
    return EstimationContext(feat, PROF, GEOM, CAM, {}, (), tables)


class Table:
    """A fallback answering every long finger at one PIP, with the table's total-flexion reading."""

    name = "table"

    def __init__(self, pip: float) -> None:
        self.angles = grasp_pose(PROF, np.full(4, pip), 0.0)
        self.tf = float(np.asarray(total_flexion_pt(self.angles, PROF)).reshape(-1)[0])

    def estimate(self, c, fingers):
        return {r: FingerAnswer(self.angles[r].copy(), "table", 0.5, total_flexion_pt=self.tf)
                for r in fingers if r > 0}

    def reset(self):
        pass


def test_the_saturation_point_is_the_table_sets_own():
    s = PostureStrategy(PROF, model_at(95.0))
    assert s.saturation(fist_tables()) == pytest.approx(SAT)
    assert 300 < SAT < 330  # the four fingers at PIP 80 on the synergies
    later = fist_tables()
    later.meta.generated["settings"]["saturation_pip_deg"] = 90.0
    assert s.saturation(later) > SAT + 10  # read from the set's settings, not a constant here
    assert s.saturation(fist_tables(frac=0.0)) is None  # built without the fist prior: never defer
    assert s.saturation(fist_tables(poses=0)) is None
    assert s.saturation(SimpleNamespace(meta=SimpleNamespace(generated={}))) is None  # older sets
    assert s.saturation(None) is None
    shipped = find_tables(PROF)
    if shipped is not None and shipped.meta.generated.get("fist_prior_poses"):
        assert s.saturation(shipped) == pytest.approx(SAT)


def test_a_saturated_frame_takes_the_tables_answer():
    table = Table(97.0)  # the table reads a clenched fist
    assert table.tf >= SAT
    s = PostureStrategy(PROF, model_at(92.0), fallback=table)  # the prior's neighbours are past PIP 80 too
    got = s.estimate(ctx(fist_tables()), [1, 2, 3, 4])
    assert set(got) == {1, 2, 3, 4}
    for r in (1, 2, 3, 4):
        assert got[r].source == "table" and got[r].extra["posture"] == "saturated"
        assert np.allclose(got[r].angles_deg, table.angles[r])
        assert got[r].angles_deg[PIP] > 95.0
    # the same frame without a fist-prior table set: the prior answers, near its own neighbours
    plain = s.estimate(ctx(fist_tables(frac=0.0)), [1, 2, 3, 4])
    for r in (1, 2, 3, 4):
        assert plain[r].source == "posture" and "posture" not in plain[r].extra
        assert abs(plain[r].angles_deg[PIP] - 92.0) < 3.0
    off = PostureStrategy(PROF, model_at(92.0), fallback=table, defer_saturated="off")
    assert all(a.source == "posture" for a in off.estimate(ctx(fist_tables()), [1, 2, 3, 4]).values())


def test_both_readings_must_be_past_the_saturation_point():
    # the table reads past it, the prior's neighbours are half bent: the prior answers ("both", the default)
    table = Table(97.0)
    half = PostureStrategy(PROF, model_at(60.0), fallback=table)
    got = half.estimate(ctx(fist_tables()), [1, 2, 3, 4])
    assert all(a.source == "posture" for a in got.values())
    assert all(a.angles_deg[PIP] < 80.0 for a in got.values())
    # ... unless told to trust the table's reading alone
    alone = PostureStrategy(PROF, model_at(60.0), fallback=table, defer_saturated="table")
    assert all(a.source == "table" for a in alone.estimate(ctx(fist_tables()), [1, 2, 3, 4]).values())
    # the prior is past it but the table is not: no deferral either
    low = PostureStrategy(PROF, model_at(95.0), fallback=Table(60.0))
    got = low.estimate(ctx(fist_tables()), [1, 2, 3, 4])
    assert all(a.source == "posture" for a in got.values())
    with pytest.raises(ValueError):
        PostureStrategy(PROF, model_at(60.0), defer_saturated="always")


def test_a_hidden_thumb_keeps_the_priors_answer_when_the_fingers_defer():
    table = Table(97.0)
    s = PostureStrategy(PROF, model_at(95.0), fallback=table)
    got = s.estimate(ctx(fist_tables()), [0, 1, 2, 3, 4])
    assert got[0].source == "posture"  # the table answers no thumb
    assert all(got[r].source == "table" for r in (1, 2, 3, 4))
    ref = PostureStrategy(PROF, model_at(95.0), fallback=table, defer_saturated="off").estimate(
        ctx(fist_tables()), [0, 1, 2, 3, 4])
    assert np.allclose(got[0].angles_deg, ref[0].angles_deg)  # per-column: the thumb's answer is unchanged
    assert np.all(np.isfinite([got[r].angles_deg[[MP_FLEX, PIP, DIP]] for r in range(5)]))


def unseen_ctx(tables, rows) -> EstimationContext:
    """The context the combiner's stale group passes: ``rows`` hidden with no sighting since the last cut."""
    from dataclasses import replace

    return replace(ctx(tables), never_seen=frozenset(rows))


def test_a_finger_never_seen_defers_on_the_tables_reading_alone():
    table = Table(97.0)  # the table reads past the saturation point, the prior's neighbours are half bent
    s = PostureStrategy(PROF, model_at(60.0), fallback=table)
    seen = s.estimate(ctx(fist_tables()), [1, 2, 3, 4])
    assert all(a.source == "posture" for a in seen.values())  # seen fingers: both readings are needed
    none = s.estimate(unseen_ctx(fist_tables(), [1, 2, 3, 4]), [1, 2, 3, 4])
    for r in (1, 2, 3, 4):
        assert none[r].source == "table" and none[r].extra["posture"] == "saturated"
        assert none[r].extra["never_seen"] is True
        assert np.allclose(none[r].angles_deg, table.angles[r])
    # per finger: the two never seen defer, the two seen keep the prior's (half-bent) answer
    mixed = s.estimate(unseen_ctx(fist_tables(), [3, 4]), [1, 2, 3, 4])
    assert [mixed[r].source for r in (1, 2, 3, 4)] == ["posture", "posture", "table", "table"]
    assert all(mixed[r].angles_deg[PIP] < 80.0 for r in (1, 2))
    # the table below the point: nobody defers, seen or not
    low = PostureStrategy(PROF, model_at(60.0), fallback=Table(60.0))
    assert all(a.source == "posture" for a in low.estimate(unseen_ctx(fist_tables(), [1, 2, 3, 4]),
                                                           [1, 2, 3, 4]).values())
    # a table set without the fist prior never defers
    assert all(a.source == "posture" for a in s.estimate(unseen_ctx(fist_tables(frac=0.0), [1, 2, 3, 4]),
                                                         [1, 2, 3, 4]).values())


def test_the_never_seen_rule_is_a_setting():
    table = Table(97.0)
    old = PostureStrategy(PROF, model_at(60.0), fallback=table, defer_unseen="both")  # the rule before
    assert all(a.source == "posture" for a in old.estimate(unseen_ctx(fist_tables(), [1, 2, 3, 4]),
                                                           [1, 2, 3, 4]).values())
    # "off" for seen fingers does not stop a never-seen one, and the other way round
    s = PostureStrategy(PROF, model_at(95.0), fallback=table, defer_saturated="off")
    got = s.estimate(unseen_ctx(fist_tables(), [2]), [1, 2, 3, 4])
    assert [got[r].source for r in (1, 2, 3, 4)] == ["posture", "table", "posture", "posture"]
    s = PostureStrategy(PROF, model_at(95.0), fallback=table, defer_unseen="off")
    got = s.estimate(unseen_ctx(fist_tables(), [2]), [1, 2, 3, 4])
    assert [got[r].source for r in (1, 2, 3, 4)] == ["table", "posture", "table", "table"]
    with pytest.raises(ValueError):
        PostureStrategy(PROF, model_at(60.0), defer_unseen="never")
