"""The table sets shipped for the built-in profiles load and match those profiles' geometry.

They are generated (`glovedrv tables build --profile NAME --out glovedrv/data/tables/NAME`); this
fails when a profile or the table format changes without regenerating them.
"""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.estimation.tables import find_tables, load_tables
from glovedrv.profile import load_hand_profile
from glovedrv.resources import data_path

DATA = data_path("tables")


@pytest.mark.parametrize("name", ["default_right", "default_left"])
def test_shipped_tables_fit_their_profile(name):
    prof = load_hand_profile(name)
    ts = load_tables(DATA / name, prof)
    assert ts.check_profile(prof, strict=True)
    assert set(ts.stacks) == {"total_flexion", "thumb_total"}
    tf = ts.stacks["total_flexion"].values
    assert np.isfinite(tf).all() and tf.min() >= 0 and tf.max() <= 400
    # a fresh store has no tables of its own: the estimator finds the shipped set
    found = find_tables(prof)
    assert found is not None and found.path == DATA / name
