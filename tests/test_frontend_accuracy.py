"""Front-end accuracy against the synthetic camera's ground truth.

A subset (every 9th frame of every built-in motion, both backgrounds, noise 2, blur 0.8) keeps
this under ~5 s; ``tools/bench_frontend.py --accuracy`` runs every 2nd frame.
"""

from __future__ import annotations

import pytest

render = pytest.importorskip("glovedrv.render", reason="the synthetic camera (glovedrv.render) is not built yet")

from glovedrv.features.evaluate import evaluate  # noqa: E402
from glovedrv.render import RenderOptions  # noqa: E402
from glovedrv.render.motion import list_motions  # noqa: E402

STEP = 9


@pytest.fixture(scope="module", params=["plain", "texture"])
def summary(request, hand, camera):
    opts = RenderOptions(seed=0, noise_sigma=2.0, blur_px=0.8, background=request.param)
    return evaluate(hand, camera, list_motions(in_view=True), step=STEP, options=opts).summary()


def test_enough_frames(summary):
    assert summary["frames"] >= 100
    assert summary["no_marker"] <= 0.01 * summary["frames"]


def test_tip_location(summary):
    t = summary["tip_px"]
    assert t["n"] >= 300
    assert t["median"] <= 1.0
    assert t["max"] <= 3.0


def test_tip_visibility(summary):
    assert summary["visibility_n"] >= 400
    assert summary["visibility_right"] >= 0.99


def test_marker_pose(summary):
    assert summary["rot_deg"]["median"] <= 1.0
    assert summary["trans_rel"]["median"] <= 0.01


@pytest.mark.parametrize("key", ["area_rel", "perimeter_rel", "aspect_rel"])
def test_silhouette_features_against_true_mask(summary, key):
    s = summary[key]
    assert s["median"] <= 0.02
    assert s["p95"] <= 0.02, f"{key}: 95 % of frames within 2 % of the true mask's figure"
