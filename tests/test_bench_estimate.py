"""``glovedrv bench estimate`` times ``glovedrv estimate`` on frames where a fingertip is hidden."""

from __future__ import annotations

import cv2
import pytest

pytest.importorskip("glovedrv.render", reason="the synthetic camera (glovedrv.render) is not built yet")

from glovedrv.bench.estimate import render_hidden_frames  # noqa: E402


def test_only_frames_with_a_hidden_tip_are_written(tmp_path):
    files, hidden_per_frame = render_hidden_frames("hidden_motion", 3, tmp_path, "default_right", "webcam_640x480")
    assert [f.name for f in files] == ["frame00000.png", "frame00001.png", "frame00002.png"]
    assert hidden_per_frame >= 1.0
    for f in files:
        assert cv2.imread(str(f)).shape == (480, 640, 3)


def test_stage_times_account_for_the_pipeline_and_time_the_strategies_it_asked(tmp_path):
    from glovedrv.bench.estimate import stage_times

    files, _ = render_hidden_frames("hidden_motion", 6, tmp_path, "default_right", "webcam_640x480")
    got = stage_times(files, "default_right", "webcam_640x480", "best", skip=2, repeats=1)
    assert {"total", "front end", "json line", "output stage", "strategy posture"} <= got.keys()
    assert all(v >= 0 for k, v in got.items() if k != "the rest (combiner, cuts, clamp)")
    assert got["front end"] > 0 and got["strategy posture"] > 0  # hidden tips: the prior answered
    parts = got["front end"] + got["output stage"] + got["json line"] + sum(
        v for k, v in got.items() if k.startswith("strategy "))
    assert parts <= got["total"] * 1.5  # per-frame minima of the parts, so roughly within the total
