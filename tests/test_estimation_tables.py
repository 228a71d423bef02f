"""Table sets: eq. 3.1 / 3.4 look-ups, neighbour filling, the on-disk format and its validation."""

from __future__ import annotations

import logging
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from glovedrv.errors import TableError
from glovedrv.estimation import tables as tmod
from glovedrv.estimation.reference import default_reference_path, load_reference
from glovedrv.estimation.tables import (
    TableSet,
    build_meta,
    fill_empty,
    geometry_hash,
    load_tables,
    make_stack,
    save_tables,
)


def linear_stack(kind="total_flexion", tilt=True):
    """Values = a bilinear-in-(A, P), linear-in-keys function, so interpolation must be exact."""
    keys0 = np.array([0.0, 50.0, 120.0, 230.0]) if kind == "total_flexion" else np.array([0.8, 1.6, 2.4])
    grid = [keys0] + ([np.array([-30.0, 0.0, 30.0]), np.array([-30.0, 30.0])] if tilt else [])
    axes = (tmod.KINDS[kind][0],) + (("pitch_deg", "roll_deg") if tilt else ())
    mesh = np.stack([m.reshape(-1) for m in np.meshgrid(*grid, indexing="ij")], axis=-1)
    n = len(mesh)
    area = np.stack([np.linspace(8000 + 10 * i, 14000 + 10 * i, 12) for i in range(n)])
    per = np.stack([np.linspace(350 - i, 500 - i, 10) for i in range(n)])
    k = mesh[:, 0, None, None]
    tilt_term = (mesh[:, 1, None, None] * 0.5 - mesh[:, 2, None, None] * 0.25) if tilt else 0.0
    vals = 0.01 * area[:, :, None] + 0.2 * per[:, None, :] + 1e-5 * area[:, :, None] * per[:, None, :] + k + tilt_term
    return make_stack(kind, axes, tuple(grid), area, per, vals, np.full(vals.shape, 5.0)), grid


def truth(a, p, k, pitch=0.0, roll=0.0, tilt=True):
    return 0.01 * a + 0.2 * p + 1e-5 * a * p + k + ((pitch * 0.5 - roll * 0.25) if tilt else 0.0)


def test_eq_3_1_and_3_4_reproduce_multilinear_functions():
    st, grid = linear_stack()
    rng = np.random.default_rng(0)
    a = rng.uniform(8100, 13900, 200)
    p = rng.uniform(352, 480, 200)
    k = rng.uniform(0, 230, 200)
    pitch, roll = rng.uniform(-30, 30, 200), rng.uniform(-30, 30, 200)
    # per-table axes differ slightly: exact only when evaluating a single table; check eq. 3.1 there
    v, c = st.lookup_table(np.zeros(200, np.intp), a, p)
    assert np.allclose(v, truth(a, p, 0.0, -30.0, -30.0))
    assert np.allclose(c, 1.0)
    val, conf = st.lookup(a, p, k, pitch, roll)
    # between tables the axes shift by <= 10 mm^2 / 1 mm: the function changes by < 1 unit there
    assert np.max(np.abs(val - truth(a, p, k, pitch, roll))) < 1.0
    for i in range(20):  # the per-frame scalar path is the same computation
        v1, c1 = st.lookup1(float(a[i]), float(p[i]), float(k[i]), float(pitch[i]), float(roll[i]))
        assert v1 == pytest.approx(val[i], abs=1e-9) and c1 == pytest.approx(conf[i], abs=1e-12)


def test_eq_3_1_is_the_printed_formula_at_a_point():
    st, _ = linear_stack(tilt=False)
    a0, da = st.area[1, 0], st.area[1, 1] - st.area[1, 0]
    p0, dp = st.perimeter[1, 0], st.perimeter[1, 1] - st.perimeter[1, 0]
    s1, s2, r1, r2 = a0 + 3 * da, a0 + 4 * da, p0 + 5 * dp, p0 + 6 * dp
    s_, r_ = s1 + 0.3 * da, r1 + 0.8 * dp
    tf = st.values[1]
    ref = (tf[3, 5] * (r2 - r_) * (s2 - s_) + tf[3, 6] * (r_ - r1) * (s2 - s_) + tf[4, 5] * (r2 - r_) * (s_ - s1)
           + tf[4, 6] * (r_ - r1) * (s_ - s1)) / ((r2 - r1) * (s2 - s1))
    assert st.lookup_table(1, s_, r_)[0] == pytest.approx(ref)
    # eq. 3.4 between keys 50 and 120 at T = 71 (the two tables share nothing else)
    t = 71.0
    v50, v120 = st.lookup_table(1, s_, r_)[0], st.lookup_table(2, s_, r_)[0]
    assert st.lookup(s_, r_, t)[0] == pytest.approx(((120 - t) * v50 + (t - 50) * v120) / 70)


def test_outside_the_table_clamps_and_lowers_confidence():
    st, _ = linear_stack(tilt=False)
    inside = st.lookup(11000.0, 420.0, 60.0)
    far = st.lookup(30000.0, 420.0, 60.0)
    assert far[1] < 0.2 * inside[1]
    assert far[0] == pytest.approx(st.lookup(st.area[:, -1].max() + 1e3, 420.0, 60.0)[0], rel=1e-3)
    lo_key = st.lookup(11000.0, 420.0, -50.0)[0]
    assert lo_key == pytest.approx(st.lookup(11000.0, 420.0, 0.0)[0])


def test_fill_empty_takes_neighbour_means_until_full():
    v = np.zeros((5, 5))
    c = np.zeros((5, 5))
    v[2, 2], c[2, 2] = 10.0, 1.0
    v[0, 0], c[0, 0] = 2.0, 1.0
    out = fill_empty(v, c)
    assert np.all(np.isfinite(out)) and out[2, 2] == 10.0 and out[0, 0] == 2.0
    assert out[2, 3] == pytest.approx(10.0) and out[0, 1] == pytest.approx(2.0)
    assert out[1, 2] == pytest.approx(10.0)  # its only sampled neighbour
    with pytest.raises(ValueError):
        fill_empty(np.zeros((3, 3)), np.zeros((3, 3)))


def test_filled_cells_report_low_confidence():
    st, grid = linear_stack(tilt=False)
    cnt = st.counts.copy()
    cnt[:, 4:8, 4:8] = 0.0
    st2 = make_stack(st.kind, st.key_axes, st.key_grid, st.area, st.perimeter, st.values, cnt)
    a, p = st.area[0, 6], st.perimeter[0, 6]
    assert st2.lookup(a, p, 0.0)[1] == pytest.approx(tmod.FILLED_QUALITY)
    assert st.lookup(a, p, 0.0)[1] == pytest.approx(1.0)


def make_set(hand):
    tf, _ = linear_stack("total_flexion")
    at, _ = linear_stack("thumb_total")
    stacks = {"total_flexion": tf, "thumb_total": at}
    return TableSet(build_meta(hand.name, hand, "metric", {"method": "test", "seed": 1}, stacks), stacks)


def test_round_trip(tmp_path, hand):
    ts = make_set(hand)
    save_tables(ts, tmp_path / "set")
    back = load_tables(tmp_path / "set", hand, strict=True)
    for k in ts.stacks:
        for name in tmod.ARRAY_NAMES:
            assert np.array_equal(getattr(back.stacks[k], name), getattr(ts.stacks[k], name))
        assert back.stacks[k].key_axes == ts.stacks[k].key_axes
    assert back.meta.geometry_hash == geometry_hash(hand)
    assert back.meta.generated["seed"] == 1
    meta = yaml.safe_load((tmp_path / "set" / "tables.yaml").read_text())
    assert meta["format"] == "glovedrv-tables" and meta["format_version"] == 1 and meta["units"]["area"] == "mm2"


def rewrite_npz(path: Path, mutate):
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    mutate(arrays)
    np.savez(path, **arrays)


@pytest.mark.parametrize("mutate, key", [
    (lambda a: a["total_flexion__values"].__setitem__((0, 0, 0), np.nan), "total_flexion__values"),
    (lambda a: a.__setitem__("total_flexion__values", a["total_flexion__values"][:, :5]), "total_flexion__values"),
    (lambda a: a.pop("thumb_total__counts"), "thumb_total__counts"),
    (lambda a: a.__setitem__("stray", np.zeros(3)), "stray"),
    (lambda a: a.__setitem__("total_flexion__counts", -a["total_flexion__counts"]), "total_flexion__counts"),
    (lambda a: a.__setitem__("total_flexion__area", a["total_flexion__area"][:, ::-1].copy()), "total_flexion__area"),
])
def test_bad_arrays_are_refused_naming_the_key(tmp_path, hand, mutate, key):
    d = save_tables(make_set(hand), tmp_path / "set")
    rewrite_npz(tmod.arrays_path(d), mutate)
    meta = yaml.safe_load((d / "tables.yaml").read_text())
    meta["arrays_sha256"] = None  # get past the integrity check to the array checks
    (d / "tables.yaml").write_text(yaml.safe_dump(meta))
    with pytest.raises(TableError) as e:
        load_tables(d)
    assert key in str(e.value) and str(d) in str(e.value)


def test_partial_write_and_bad_metadata_are_refused(tmp_path, hand, monkeypatch):
    d = save_tables(make_set(hand), tmp_path / "set")
    rewrite_npz(tmod.arrays_path(d), lambda a: None)  # new bytes, stale hash: a torn write
    with pytest.raises(TableError, match="arrays_sha256"):
        load_tables(d)
    d = save_tables(make_set(hand), tmp_path / "set2")
    raw = yaml.safe_load((d / "tables.yaml").read_text())
    for change, match in ((("format_version", 9), "format_version"), (("kinds", {}), "kinds"),
                          (("surprise", 1), "surprise"), (("normalisation", "pixels"), "normalisation")):
        bad = dict(raw)
        bad[change[0]] = change[1]
        (d / "tables.yaml").write_text(yaml.safe_dump(bad))
        with pytest.raises(TableError, match=match):
            load_tables(d)
    (d / "tables.yaml").write_text(yaml.safe_dump(raw))
    monkeypatch.setattr(tmod, "MAX_ARRAY_BYTES", 100)
    with pytest.raises(TableError, match="over the"):
        load_tables(d)
    with pytest.raises(TableError, match="not a table-set directory"):
        load_tables(tmp_path / "nothing")
    (tmp_path / "junk").mkdir()
    raw.pop("arrays_file")  # the junk set's arrays are in the legacy tables.npz
    (tmp_path / "junk" / "tables.yaml").write_text(yaml.safe_dump(raw))
    with zipfile.ZipFile(tmp_path / "junk" / "tables.npz", "w") as zf:
        zf.writestr("x.txt", "hello")
    with pytest.raises(TableError):
        load_tables(tmp_path / "junk")


def test_profile_checks(tmp_path, hand, left_hand, caplog):
    d = save_tables(make_set(hand), tmp_path / "set")
    with pytest.raises(TableError, match="left"):
        load_tables(d, left_hand)
    other = hand.model_copy(update={"name": "other"})
    longer = hand.model_validate({**hand.model_dump(mode="python"), "name": "longer",
                                  "palm": {**hand.palm.model_dump(), "thickness_mm": 30.0}})
    assert load_tables(d, other).check_profile(other)  # same geometry, other name: fine
    with caplog.at_level(logging.WARNING):
        assert not load_tables(d).check_profile(longer)
    assert "geometry_hash" in caplog.text
    with pytest.raises(TableError, match="geometry_hash"):
        load_tables(d, longer, strict=True)


def test_thesis_reference_loads_into_the_format(tmp_path):
    assert default_reference_path().is_file()  # ships in the package
    ref = load_reference()
    tf, at = ref.total_flexion, ref.thumb_total
    assert ref.meta.normalisation == "thesis"
    assert tf.shape == (1, 12, 12) and at.shape == (3, 12, 12)
    assert list(at.key_grid[0]) == [0.8, 1.6, 2.4]
    assert np.all(np.diff(tf.area[0]) > 0) and tf.area[0, -1] > 2.4e9  # ascending, px mm^2 (x 1e7 undone)
    # the printed first row is the LARGEST area: here the last row; printed [0][3] = 216
    assert tf.values[0, -1, 3] == 216 and tf.values[0, 0, 0] == 400
    assert tf.counts[0, -1, 0] == 0 and tf.counts[0, -1, 3] == 1  # printed 0 = no data
    # a look-up at a printed cell's centre returns the printed value
    assert tf.lookup(tf.area[0, 5], tf.perimeter[0, 4], 110.0)[0] == pytest.approx(tf.values[0, 5, 4])
    save_tables(ref, tmp_path / "ref")
    assert load_tables(tmp_path / "ref").thumb_total.shape == (3, 12, 12)


def test_reference_errors_are_table_errors(tmp_path):
    with pytest.raises(TableError, match="--reference"):
        load_reference(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("t: {aspect: 1.0, area_edges: [1, 2], perimeter_edges: [1, 2], values: [[1, 2], [3, 4]]}\n")
    with pytest.raises(TableError, match="area_edges"):
        load_reference(bad)


def test_save_replaces_the_arrays_file_and_removes_the_old_one(tmp_path, hand):
    ts = make_set(hand)
    d = save_tables(ts, tmp_path / "set")
    first = tmod.arrays_path(d)
    assert first.name.startswith("tables-") and first.is_file()
    sb = {k: tmod.make_stack(s.kind, s.key_axes, s.key_grid, s.area, s.perimeter, s.values + 1.0, s.counts)
          for k, s in ts.stacks.items()}
    save_tables(tmod.TableSet(ts.meta, sb), d)
    second = tmod.arrays_path(d)
    assert second != first and second.is_file() and not first.exists()
    assert sorted(p.name for p in d.iterdir()) == sorted([second.name, "tables.yaml"])
    back = load_tables(d)
    assert np.array_equal(back.stacks["total_flexion"].values, sb["total_flexion"].values)
