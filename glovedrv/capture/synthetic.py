"""Capture source: the synthetic camera playing a keyframed motion (``synthetic[:MOTION]``).

Frames carry their ground truth (``Frame.truth``, docs/conventions.md keys). Frame
``seq`` (from 0) shows the motion at ``t = seq / fps`` (wrapped when looping),
and ``timestamp_ns = offset_ns + round(seq / fps * 1e9)`` -- a synthetic clock, so
runs are reproducible; ``realtime=True`` additionally paces ``read`` to the fps.
A finite (non-looping) source reports ``SourceState.ENDED`` after the last frame.

``process=True`` renders in a child process, the way a real camera delivers
frames while the host computes: the renderer's ~4 ms of Python per frame then
does not compete with the estimator for the interpreter lock. Paced
(``realtime``), each frame is asked for one render time (recent p90 x 1.25 +
4 ms, but not within 8 ms after the previous frame was due) before it is due,
so the stand-in camera works while the daemon idles
instead of beside the estimator; unpaced, the next frame is rendered while this
one is used. The child runs at a lower priority (niceness +10), and frames come
back through shared memory (the first through the pipe, to size the block).
``glovedrv run`` turns it on (``--render-in-process`` turns it off); tests and
``glovedrv render`` render in process.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from multiprocessing import shared_memory
from typing import Any

import numpy as np
import numpy.typing as npt

from glovedrv.capture import render_spawn
from glovedrv.capture.two_hands import (
    TWO_HAND_MOTIONS,
    Hands,
    HandsMotion,
    dump_hands,
    hands_for,
    load_hands,
    make_camera,
    two_hand_motion,
)
from glovedrv.errors import UsageError
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.interfaces import SourceState
from glovedrv.profile.models import CameraProfile
from glovedrv.render.motion import Motion, load_motion
from glovedrv.render.options import RenderOptions
from glovedrv.settings import Settings
from glovedrv.types import Frame

log = logging.getLogger(__name__)

DEFAULT_MOTION = "demo"
START_TIMEOUT_S = 60.0  # open() waits at most this long for the render process's first frame
PR_SET_TIMERSLACK = 29  # prctl(2)
LEAVE_S = 0.008  # paced: no render request within this long after a frame is due (the daemon's busy time)
RENDER_NICE = 10  # the render process's niceness increment: a real camera costs the host no CPU
OPTION_KEYS = ("seed", "noise_sigma", "blur_px", "brightness", "background", "scale", "markers", "aruco", "sleeve")


def _render_worker(conn: Any, end_process: bool = False) -> None:
    """Child process: wait for the set-up ``(hand data, camera data, RenderOptions, motion or None)``, then
    render ``(seq, pose or motion time s, shm name or None)`` requests until ``None`` or the parent goes
    away (a motion time is turned into a pose here, with ``motion``); then, with ``end_process``, the
    process ends at once (``os._exit``).

    With a shared-memory block named in the request (and big enough), the image goes there and
    the answer carries only ``("shm", shape, dtype)`` in its place; otherwise the image is pickled.
    """
    try:
        setup = conn.recv()  # (started before the daemon knew what to render: glovedrv.capture.render_spawn)
    except (EOFError, OSError):
        setup = None
    if setup is None:
        if end_process:
            _end_process()
        return
    hand_data, camera_data, options, motion = setup
    niced = False  # the stand-in camera yields the CPU to the daemon it feeds -- once its first frame is out,
    # so that on a busy machine the daemon's start-up does not wait seconds for a low-priority first render
    camera = CameraProfile.model_validate(camera_data)
    cam = make_camera(load_hands(hand_data), camera, options)
    blocks: dict[str, shared_memory.SharedMemory] = {}
    try:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return
            if msg is None:
                return
            seq, pose = msg[0], msg[1]
            shm = _attach(blocks, msg[2]) if len(msg) > 2 and msg[2] else None
            try:
                t0 = time.perf_counter()
                if isinstance(pose, float):
                    assert motion is not None
                    pose = motion.pose_at(pose)
                res = cam.render(pose, seq)
                image: Any = res.image
                if shm is not None and image.nbytes <= shm.size:
                    np.ndarray(image.shape, image.dtype, buffer=shm.buf)[...] = image
                    image = ("shm", image.shape, image.dtype.str)
                conn.send((seq, image, res.truth, None, time.perf_counter() - t0))
                if not niced:
                    niced = True
                    with contextlib.suppress(OSError):
                        os.nice(RENDER_NICE)
            except Exception as e:  # noqa: BLE001 - reported to the parent, which stops the source
                conn.send((seq, None, None, f"{type(e).__name__}: {e}"))
    finally:
        for block in blocks.values():
            block.close()
        if end_process and sys.exc_info()[0] is None:  # asked to stop, not failing (that is reported as usual)
            _end_process()


def _end_process() -> None:
    """End the render process now that its blocks are closed, without the interpreter's teardown: for this
    niced process on a loaded machine that took seconds, and the daemon's stop waited for it."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(0)


def _attach(blocks: dict[str, shared_memory.SharedMemory], name: str) -> shared_memory.SharedMemory | None:
    """The parent's block ``name`` (attached once); the parent owns it and unlinks it."""
    if name not in blocks:
        try:
            block = shared_memory.SharedMemory(name=name)
        except OSError:
            return None
        # (Python < 3.13 registers an attached block with the resource tracker too; a spawned child
        # shares the parent's tracker, which keeps one entry per name, so the parent's unlink clears it)
        blocks[name] = block
    return blocks[name]


_SLACK_SET = threading.local()


def _tight_timer_slack() -> None:
    """Linux: 1 us timer slack for the calling thread (once), so a paced source wakes when its frame is due
    instead of up to the default 50 us later (that lateness would count as latency). No-op elsewhere."""
    if getattr(_SLACK_SET, "done", False):
        return
    _SLACK_SET.done = True
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_TIMERSLACK, 1000, 0, 0, 0)


CLOSE_WAIT_S = 0.1  # how long a closing source waits for its render process before terminating it


def _stop_render_process(proc: Any) -> None:
    """Let a render process end: it ends at once unless mid-render (niced: slow on a loaded machine); after
    :data:`CLOSE_WAIT_S` it is terminated (a frame nobody will read is not worth waiting for) and reaped."""
    proc.join(CLOSE_WAIT_S)
    if proc.is_alive():
        proc.terminate()
        proc.join(1.0)


class _RenderProcess:
    """A render worker process (spawned, daemonic) and the pipe to it.

    Frames come back through a shared-memory block once the first one (pickled through the
    pipe) has given the image size: one ``memcpy`` out of the block instead of pickling ~1 MB
    through the pipe (which cost the capture thread ~1.3 ms of CPU per 640x480 frame). One block
    is enough: the next frame is requested only after this one has been copied out.
    """

    def __init__(self, hand: Hands, camera: CameraProfile, options: RenderOptions,
                 motion: Motion | HandsMotion | None = None, use_shm: bool = True) -> None:
        setup = (dump_hands(hand), camera.model_dump(mode="json"), options, motion)
        self.proc, self.conn = render_spawn.take()  # started first thing by `glovedrv run`, else now
        try:
            self.conn.send(setup)
        except (OSError, ValueError):  # the waiting process died since it was checked: a new one
            self.conn.close()
            _stop_render_process(self.proc)
            self.proc, self.conn = render_spawn.spawn()
            self.conn.send(setup)
        self.pending: int | None = None
        self.use_shm = use_shm
        self.shm: shared_memory.SharedMemory | None = None
        self.render_s: deque[float] = deque(maxlen=30)  # how long the last renders took (child's wall time)

    def lead_s(self, period_s: float) -> float:
        """How long before a frame is due to ask for it: the renders' p90 x 1.25 + 4 ms, but not earlier
        than ``LEAVE_S`` after the previous frame was due (the daemon is busy with that one then)."""
        if len(self.render_s) < 5:
            return period_s
        p90 = sorted(self.render_s)[int(0.9 * (len(self.render_s) - 1))]
        return min(max(period_s - LEAVE_S, 0.5 * period_s), 1.25 * p90 + 0.004)

    def request(self, seq: int, pose: Any) -> None:
        """Ask for frame ``seq`` showing ``pose`` (a Pose, or a motion time in seconds as a float)."""
        self.conn.send((seq, pose, self.shm.name if self.shm is not None else None))
        self.pending = seq

    def wait_ready(self, timeout_s: float) -> bool:
        """Wait until the requested frame is ready (or the child died / ``timeout_s`` passed)."""
        end = time.monotonic() + timeout_s
        while not self.conn.poll(0.05):
            if not self.proc.is_alive() or time.monotonic() > end:
                return False
        return True

    def image(self, got: Any) -> npt.NDArray[np.uint8]:
        """The frame from an answer's image field: a copy out of the block, or the pickled array."""
        if isinstance(got, tuple) and got and got[0] == "shm":
            assert self.shm is not None
            _, shape, dtype = got
            return np.ndarray(shape, np.dtype(dtype), buffer=self.shm.buf).copy()
        if self.use_shm and self.shm is None and isinstance(got, np.ndarray):
            try:
                self.shm = shared_memory.SharedMemory(create=True, size=max(int(got.nbytes), 1))
            except OSError as e:  # no /dev/shm: keep pickling
                log.info("synthetic source: no shared memory (%s); frames go through the pipe", e)
                self.use_shm = False
        return got

    def close(self) -> None:
        try:
            self.conn.send(None)
        except (OSError, ValueError):
            pass
        _stop_render_process(self.proc)
        self.conn.close()
        if self.shm is not None:
            self.shm.close()
            with contextlib.suppress(OSError):
                self.shm.unlink()
            self.shm = None


class SyntheticSource:
    """interfaces.CaptureSource rendering ``motion`` with ``SyntheticCamera``; use as a context manager.

    ``hand`` may be a tuple of profiles with a :class:`~glovedrv.capture.two_hands.HandsMotion`: then
    every frame shows those hands (glovedrv.capture.two_hands).
    """

    def __init__(self, hand: Hands, camera: CameraProfile, motion: Motion | HandsMotion, *,
                 options: RenderOptions = RenderOptions(), loop: bool = False, realtime: bool = False,
                 offset_ns: int = 0, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, process: bool = False) -> None:
        self.hand = hand
        self.camera = camera
        self.motion = motion
        self.options = options
        self.loop = loop
        self.realtime = realtime
        self.offset_ns = int(offset_ns)
        self.name = f"synthetic:{motion.name}"
        self._clock = clock
        self._sleep = sleep
        self._cam: Any = None  # a SyntheticCamera (a HandsCamera for several hands)
        self._process = process
        self._worker: _RenderProcess | None = None
        self._ready: tuple[Any, dict[str, Any]] | None = None  # paced: frame ``_seq`` received, not yet due
        self._seq = 0
        self._t0 = 0.0
        self._state = SourceState.CLOSED
        n = motion.frame_count
        # a looping file's last keyframe equals its first: play that frame once per pass
        self._period = n - 1 if (motion.loop and n > 1) else n

    @property
    def state(self) -> SourceState:
        return self._state

    @property
    def fps(self) -> float:
        return self.motion.fps

    @property
    def frame_count(self) -> int | None:
        """Frames this source delivers (None when looping)."""
        return None if self.loop else self.motion.frame_count

    def prestart(self) -> None:
        """Start the render process now and ask it for frame 0 (it takes ~1 s to import and render that frame),
        so that happens while the daemon warms its pipeline up instead of after; :meth:`open` then only waits
        for it. (Frame 0 shows motion time 0 whenever it is rendered; the clock starts at :meth:`open`.)"""
        if self._process and self._worker is None:
            self._worker = _RenderProcess(self.hand, self.camera, self.options, self.motion)
            self._worker.request(0, float(self.time_of(0)))

    def open(self) -> None:
        self._state = SourceState.OPENING
        if self._process:
            self.prestart()
            assert self._worker is not None
            # the clock starts once the child has rendered frame 0 (asked for by prestart; its start-up takes
            # ~1 s): a paced source would otherwise begin a second behind and deliver a burst of late frames
            self._worker.wait_ready(START_TIMEOUT_S)
        else:
            self._cam = make_camera(self.hand, self.camera, self.options)
        self._seq = 0
        self._ready = None
        self._t0 = self._clock()
        self._state = SourceState.STREAMING
        log.info("%s: %d frames at %.3g fps%s", self.name, self.motion.frame_count, self.fps,
                 " (looping)" if self.loop else "")

    def time_of(self, seq: int) -> float:
        """Motion time (s) shown by frame ``seq``."""
        i = seq % self._period if self.loop else min(seq, self.motion.frame_count - 1)
        return i / self.motion.fps

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        if self._state is not SourceState.STREAMING or (self._cam is None and self._worker is None):
            return None
        seq = self._seq
        if not self.loop and seq >= self.motion.frame_count:
            self._state = SourceState.ENDED
            return None
        if self.realtime:
            due = self._t0 + seq / self.motion.fps
            w = self._worker
            if w is not None and w.pending != seq:
                # just in time: ask for the frame one render time before it is due, so the stand-in
                # camera renders while the daemon idles rather than while it estimates the last frame
                # (on 2 cores that overlap cost the pipeline ~1 ms of CPU per frame)
                ask = due - w.lead_s(1.0 / self.motion.fps) - self._clock()
                if ask > 0:
                    self._sleep(min(ask, max(timeout_s, 0.0)))
                    if ask > timeout_s:
                        return None
                w.request(seq, float(self.time_of(seq)))
            if w is not None and self._ready is None:
                # the stand-in camera's own transport (the render, the copy out of shared memory) happens
                # before the frame is due, as a real camera's exposure and readout happen before its
                # timestamp: the frame is handed over at its capture time, not a copy later
                got = self._from_worker(seq, timeout_s)
                if got is None:
                    return None
                self._ready = got
            _tight_timer_slack()
            wait = due - self._clock()
            if wait > 0:
                self._sleep(min(wait, max(timeout_s, 0.0)))
                if wait > timeout_s:
                    return None
        if self._worker is not None:
            got = self._ready if self._ready is not None else self._from_worker(seq, timeout_s)
            self._ready = None
            if got is None:
                return None
            image, raw_truth = got
        else:
            assert self._cam is not None
            res = self._cam.render(self.motion.pose_at(self.time_of(seq)), seq)
            image, raw_truth = res.image, res.truth
        name = f"{seq:06d}.png"
        truth = dict(raw_truth)
        truth["frame"] = name
        truth["t_motion_s"] = self.time_of(seq)
        self._seq = seq + 1
        return Frame(image=image, seq=seq, timestamp_ns=self.offset_ns + round(seq / self.motion.fps * 1e9),
                     source=self.name, truth=truth, name=name)

    def _from_worker(self, seq: int, timeout_s: float) -> tuple[Any, dict[str, Any]] | None:
        """Frame ``seq`` from the render process (asking for it if not yet asked), then ask for the next."""
        w = self._worker
        assert w is not None
        if w.pending != seq:
            w.request(seq, float(self.time_of(seq)))  # the child turns the motion time into a pose
        if not w.conn.poll(max(timeout_s, 0.0)):
            if not w.proc.is_alive():
                log.error("%s: the render process died (exit code %s)", self.name, w.proc.exitcode)
                self._state = SourceState.FAILED
            return None
        msg = w.conn.recv()
        got_seq, image, truth, error = msg[:4]
        if len(msg) > 4 and msg[4] is not None:
            w.render_s.append(float(msg[4]))
        if error is not None or got_seq != seq:
            log.error("%s: render process failed on frame %d: %s", self.name, got_seq, error or "out of order")
            self._state = SourceState.FAILED
            return None
        image = w.image(image)  # copied out of shared memory before the next frame is asked for
        nxt = seq + 1
        if not self.realtime and (self.loop or nxt < self.motion.frame_count):
            w.request(nxt, float(self.time_of(nxt)))  # unpaced: rendered while this one is used
        return image, truth

    def close(self) -> None:
        if self._worker is not None:
            self._worker.close()
            self._worker = None
        self._cam = None
        self._state = SourceState.CLOSED

    def __enter__(self) -> SyntheticSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def options_from_settings(settings: Settings) -> RenderOptions:
    """RenderOptions from the ``render`` setting (RenderOptions or mapping) and/or flat keys in ``extra``."""
    base = settings.render
    values: dict[str, Any] = {}
    if isinstance(base, RenderOptions):
        values = {k: getattr(base, k) for k in OPTION_KEYS}
    elif isinstance(base, Mapping):
        values = dict(base)
    elif base is not None:
        raise UsageError(f"setting 'render' must be RenderOptions or a mapping, got {type(base).__name__}")
    values.update({k: settings.extra[k] for k in OPTION_KEYS if k in settings.extra})
    unknown = set(values) - set(OPTION_KEYS)
    if unknown:
        raise UsageError(f"unknown render setting {sorted(unknown)[0]!r} (known: {', '.join(OPTION_KEYS)})")
    try:
        return RenderOptions(**values)
    except (TypeError, ValueError) as e:
        raise UsageError(f"synthetic source: {e}") from None


def make_source(spec: str, ctx: Any) -> SyntheticSource:
    """Factory for ``--source synthetic[:MOTION]``: ``spec`` is a motion name or path ('' = demo).

    Settings read (:class:`glovedrv.settings.Settings`): render options (see :func:`options_from_settings`),
    ``loop``, ``realtime`` (pace to the fps), ``offset_ns`` (added to every timestamp) and
    ``render_process`` (render in a child process). A two-hand motion (``two_hands``) shows ``hands``
    (the daemon's profiles), else ``ctx.hand`` and the other side's default profile.
    """
    settings: Settings = ctx.settings
    hand: Hands = ctx.hand
    motion: Motion | HandsMotion
    if spec in TWO_HAND_MOTIONS:
        hand = hands_for(ctx.hand, settings.hands)
        motion = two_hand_motion(spec, hand)
    else:
        motion = load_motion(spec or DEFAULT_MOTION, ctx.hand)
    return SyntheticSource(hand, ctx.camera, motion, options=options_from_settings(settings),
                           loop=settings.loop, realtime=settings.realtime, offset_ns=int(settings.offset_ns),
                           process=settings.render_process)


@hookimpl
def glovedrv_register_sources(register: Register) -> None:
    """Built-in plugin: ``--source synthetic[:MOTION]`` (the synthetic camera playing a motion)."""
    register("synthetic", make_source)
