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
