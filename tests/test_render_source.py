"""The synthetic capture source and its plugin registration."""

from __future__ import annotations

import numpy as np
import pytest

from glovedrv.capture.synthetic import SyntheticSource, make_source
from glovedrv.errors import ProfileError, UsageError
from glovedrv.hookspecs import ComponentContext
from glovedrv.interfaces import CaptureSource, SourceState
from glovedrv.render import RenderOptions
from glovedrv.render.motion import load_motion


def test_plays_a_motion_to_the_end(hand, camera):
    m = load_motion("open_to_fist", hand)
    src = SyntheticSource(hand, camera, m, options=RenderOptions(scale=0.25), offset_ns=1000)
    assert isinstance(src, CaptureSource)
    frames = []
    with src:
        assert src.state is SourceState.STREAMING
        while (f := src.read()) is not None:
            frames.append(f)
        assert src.state is SourceState.ENDED
    assert src.state is SourceState.CLOSED
    assert len(frames) == m.frame_count
    assert [f.seq for f in frames] == list(range(len(frames)))
    for f in frames[:5]:
        assert f.timestamp_ns == 1000 + round(f.seq / m.fps * 1e9)
        assert f.truth is not None and f.truth["seq"] == f.seq and f.truth["frame"] == f.name
        assert f.image.shape == (120, 160, 3)
    # the pose in the truth is the motion's pose at seq / fps
    np.testing.assert_allclose(frames[20].truth["angles_deg"]["index"]["pip"],
                               m.pose_at(20 / m.fps).angles_deg[1, 2], atol=1e-9)


def test_loops_when_asked(hand, camera):
    m = load_motion("open_to_fist", hand)
    src = SyntheticSource(hand, camera, m, options=RenderOptions(scale=0.1), loop=True)
    with src:
        period = m.frame_count - 1  # a looping file's last frame equals its first
        for _ in range(period + 2):
            f = src.read()
        assert f is not None and f.seq == period + 1 and src.state is SourceState.STREAMING
        assert f.truth["t_motion_s"] == pytest.approx(1 / m.fps)


def test_realtime_paces_reads(hand, camera):
    clock = [0.0]
    slept = []

    def sleep(s):
        slept.append(s)
        clock[0] += s

    src = SyntheticSource(hand, camera, load_motion("grasp_ball", hand), options=RenderOptions(scale=0.1),
                          realtime=True, clock=lambda: clock[0], sleep=sleep)
    with src:
        for _ in range(4):
            assert src.read() is not None
    assert sum(slept) == pytest.approx(3 / 30)


def test_factory_and_plugin_registration(hand, camera):
    from glovedrv.plugins import collect, get_plugin_manager

    ctx = ComponentContext(hand, camera, {"loop": True, "noise_sigma": 2.0, "scale": 0.25, "other": 1})
    reg = collect(get_plugin_manager())
    src = reg.source("synthetic:scissors", ctx)
    assert src.name == "synthetic:scissors" and src.loop and src.options.noise_sigma == 2.0
    assert make_source("", ComponentContext(hand, camera)).motion.name == "demo"
    with pytest.raises(ProfileError):
        make_source("nonexistent_motion", ctx)
    with pytest.raises(UsageError):
        make_source("", ComponentContext(hand, camera, {"loop": "yes"}))
    with pytest.raises(UsageError):
        make_source("", ComponentContext(hand, camera, {"render": {"noise": 3}}))


def test_render_process_gives_the_same_frames_as_rendering_in_process(hand, camera):
    """--source synthetic in `glovedrv run` renders in a child process; the frames must not change."""
    import numpy as np

    from glovedrv.capture.synthetic import SyntheticSource
    from glovedrv.render.motion import load_motion

    motion = load_motion("open_to_fist")
    with SyntheticSource(hand, camera, motion) as a, SyntheticSource(hand, camera, motion, process=True) as b:
        for _ in range(4):
            fa, fb = a.read(), b.read(timeout_s=30.0)
            assert fb is not None and fa.seq == fb.seq
            assert np.array_equal(fa.image, fb.image)
            assert fa.truth["tips_px"] == fb.truth["tips_px"]
        worker = b._worker.proc
    assert not worker.is_alive()  # closed with the source
