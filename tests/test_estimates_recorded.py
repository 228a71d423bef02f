"""Estimates equal the recorded ones: glovedrv.bench.heldout's motions (policies thesis and best) and the
daemon's demo motion, replayed as front-end features through the pipeline frame by frame.

The references (tests/data/estimates_*) were recorded with tools/record_estimates.py. Every finger's
source must match exactly; the angles must match to ``TOL_DEG``.
"""

from __future__ import annotations

import numpy as np
import pytest
from estimates_replay import REFERENCE_FILE, estimate_stream, load_streams, posture_model

TOL_DEG = 0.0  # exact: one implementation of every rule on the estimation path


@pytest.fixture(scope="module")
def streams():
    return load_streams()


@pytest.fixture(scope="module")
def reference():
    with np.load(REFERENCE_FILE) as ref:
        return {k: ref[k] for k in ref.files}


def _cases():
    with np.load(REFERENCE_FILE) as ref:
        keys = sorted({k.rsplit("|", 1)[0] for k in ref.files})
    return [tuple(k.split("|")) for k in keys]


@pytest.mark.parametrize(("stream", "policy"), _cases())
def test_estimates_match_the_recording(streams, reference, stream, policy):
    angles, sources = estimate_stream(streams[stream], policy, stream == "demo", posture_model())
    want_a, want_s = reference[f"{stream}|{policy}|angles"], reference[f"{stream}|{policy}|sources"]
    assert angles.shape == want_a.shape and np.isfinite(angles).all()
    bad = np.argwhere(sources != want_s)
    assert not len(bad), f"{stream} {policy}: frame {bad[0][0]} finger {bad[0][1]}: source " \
                         f"{sources[tuple(bad[0])]!r}, recorded {want_s[tuple(bad[0])]!r}"
    np.testing.assert_allclose(angles, want_a, rtol=0, atol=TOL_DEG, err_msg=f"{stream} {policy}")


def test_the_recording_covers_hidden_fingers_and_both_policies(reference):
    srcs = set(np.concatenate([v.ravel() for k, v in reference.items() if k.endswith("|sources")]))
    assert {"ik", "table", "aspect_table", "posture", "shadow"} <= srcs  # the hidden-finger strategies are exercised
    assert any(k.endswith("|thesis|angles") for k in reference) and "demo|best|angles" in reference
