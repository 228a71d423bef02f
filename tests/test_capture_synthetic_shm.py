"""The synthetic source's render process hands frames over through shared memory, not the pipe."""

from __future__ import annotations

import signal
from multiprocessing import shared_memory

import numpy as np
import pytest

pytest.importorskip("glovedrv.render", reason="the synthetic camera (glovedrv.render) is not built yet")

from glovedrv.capture.synthetic import SyntheticSource  # noqa: E402
from glovedrv.render.motion import load_motion  # noqa: E402


def test_frames_come_through_shared_memory_and_match_in_process_rendering(hand, camera):
    motion = load_motion("grasp_ball", hand)  # moves from its first frame on
    with SyntheticSource(hand, camera, motion) as a, SyntheticSource(hand, camera, motion, process=True) as b:
        w = b._worker
        pairs = []
        for _ in range(5):
            fa, fb = a.read(), b.read(5.0)
            assert fb is not None and fb.seq == fa.seq
            assert fa.truth["tips_px"] == fb.truth["tips_px"]
            pairs.append((fa.image, fb.image))
        assert w.shm is not None and w.shm.size >= pairs[0][1].nbytes  # set up after the first (pickled) frame
        name = w.shm.name
        # every frame is its own copy: reusing the block for the next frames did not change earlier ones
        for ia, ib in pairs:
            np.testing.assert_array_equal(ia, ib)
        assert not np.array_equal(pairs[1][1], pairs[4][1])
    with pytest.raises(FileNotFoundError):  # closing the source unlinked the block
        shared_memory.SharedMemory(name=name)


def test_without_shared_memory_frames_still_come_through_the_pipe(hand, camera, monkeypatch):
    import glovedrv.capture.synthetic as syn

    def no_shm(*a, **k):
        raise OSError("no /dev/shm here")

    monkeypatch.setattr(syn.shared_memory, "SharedMemory", no_shm)
    motion = load_motion("open_to_fist", hand)
    with SyntheticSource(hand, camera, motion, process=True) as b:
        frames = [b.read(5.0) for _ in range(3)]
        assert all(f is not None and f.image.shape == (camera.height, camera.width, 3) for f in frames)
        assert b._worker.shm is None and not b._worker.use_shm


def test_paced_frames_are_asked_for_just_in_time_unpaced_ones_ahead(hand, camera):
    motion = load_motion("grasp_ball", hand)
    with SyntheticSource(hand, camera, motion, realtime=True, process=True) as paced, \
            SyntheticSource(hand, camera, motion, process=True) as unpaced:
        for _ in range(3):
            f = paced.read(2.0)
            assert f is not None and paced._worker.pending == f.seq  # the next one is not asked for yet
            g = unpaced.read(5.0)
            assert g is not None and unpaced._worker.pending == g.seq + 1  # rendered while this one is used
        assert len(paced._worker.render_s) >= 3 and all(0 < r < 5 for r in paced._worker.render_s)


def test_lead_time_follows_the_render_time_within_bounds():
    from collections import deque

    from glovedrv.capture.synthetic import LEAVE_S, _RenderProcess

    class Stub:
        def __init__(self, times):
            self.render_s = deque(times, maxlen=30)

    period = 1 / 30
    assert _RenderProcess.lead_s(Stub([0.005] * 3), period) == period  # too little history: ask at once
    assert _RenderProcess.lead_s(Stub([0.006] * 20), period) == pytest.approx(1.25 * 0.006 + 0.004)
    assert _RenderProcess.lead_s(Stub([0.05] * 20), period) == pytest.approx(period - LEAVE_S)  # slow renders
    assert _RenderProcess.lead_s(Stub([0.05] * 20), 1 / 100) == pytest.approx(0.5 / 100)


def test_a_paced_frame_is_received_before_it_is_due_and_kept_across_a_timeout(hand, camera):
    """The stand-in camera's transport (render, copy out of shared memory) happens before the frame's
    timestamp; a read that times out before the frame is due keeps the received frame for the next read."""
    motion = load_motion("grasp_ball", hand)
    now = [0.0]
    sleeps = []  # (seconds, frame in hand?)
    with SyntheticSource(hand, camera, motion, realtime=True, process=True,
                         clock=lambda: now[0], sleep=lambda s: sleeps.append((s, src._ready is not None))) as src:
        assert src.read(2.0) is not None  # frame 0: due at once
        w = src._worker
        w.request(1, float(src.time_of(1)))  # asked for and rendered ahead ...
        assert w.wait_ready(10.0)
        now[0] = src._t0 + 1 / motion.fps - 1.0  # ... but due only in 1 s
        assert src.read(0.05) is None and src._ready is not None and src._seq == 1
        assert sleeps[-1] == (0.05, True)  # waited for the due time with the frame received
        now[0] += 1.0  # due now
        f = src.read(0.05)
        assert f is not None and f.seq == 1 and src._ready is None
        assert f.timestamp_ns == round(1 / motion.fps * 1e9)


def test_prestart_asks_for_frame_0_and_open_waits_for_that_answer(hand, camera):
    motion = load_motion("grasp_ball", hand)
    src = SyntheticSource(hand, camera, motion, realtime=True, process=True)
    try:
        src.prestart()
        w = src._worker
        assert w is not None and w.pending == 0  # rendered while the daemon loads, before open()
        assert w.wait_ready(60.0)  # the answer came without anything else being asked
        src.open()
        assert src._worker is w
        f = src.read(5.0)
        with SyntheticSource(hand, camera, motion) as ref:
            r = ref.read()
        assert f is not None and f.seq == 0 and f.timestamp_ns == r.timestamp_ns
        np.testing.assert_array_equal(f.image, r.image)
    finally:
        src.close()


def test_a_render_process_started_before_the_source_is_the_one_it_uses(hand, camera):
    from glovedrv.capture import render_spawn as syn

    syn.start_render_process()
    syn.start_render_process()  # one is waiting already: no second
    assert len(syn._SPARE) == 1
    spare = syn._SPARE[0][0]
    motion = load_motion("grasp_ball", hand)
    with SyntheticSource(hand, camera, motion, process=True) as b, SyntheticSource(hand, camera, motion) as a:
        assert b._worker.proc is spare and not syn._SPARE  # taken and set up for this source
        for _ in range(2):
            fa, fb = a.read(), b.read(5.0)
            assert fb is not None and fb.seq == fa.seq
            np.testing.assert_array_equal(fa.image, fb.image)
    spare.join(5.0)
    # ended with its source: it quits when told, or (niced, mid-render on a loaded machine) is terminated
    # after the source's short wait
    assert spare.exitcode in (0, -signal.SIGTERM)


def test_a_render_process_never_set_up_ends_when_told(hand, camera):
    from glovedrv.capture import render_spawn as syn

    syn.start_render_process()
    proc, conn = syn._SPARE.pop()
    conn.send(None)  # what closing does
    proc.join(60.0)
    assert proc.exitcode == 0
    conn.close()


def test_a_render_process_that_died_before_use_is_replaced(hand, camera):
    from glovedrv.capture import render_spawn as syn

    syn.start_render_process()
    dead = syn._SPARE[0][0]
    dead.kill()
    dead.join(10.0)
    with SyntheticSource(hand, camera, load_motion("grasp_ball", hand), process=True) as b:
        assert b._worker.proc is not dead and not syn._SPARE
        assert b.read(5.0) is not None


def test_a_waiting_render_process_whose_pipe_broke_after_the_check_is_replaced(hand, camera, monkeypatch):
    from glovedrv.capture import render_spawn as syn

    proc, conn = syn.spawn()
    conn.close()  # as if it had died between take()'s check and the set-up: sending fails
    monkeypatch.setattr(syn, "take", lambda: (proc, conn))
    motion = load_motion("grasp_ball", hand)
    with SyntheticSource(hand, camera, motion, process=True) as b:
        assert b._worker.proc is not proc
        assert b.read(5.0) is not None
    proc.join(5.0)
    assert not proc.is_alive()  # the broken one was not left behind
