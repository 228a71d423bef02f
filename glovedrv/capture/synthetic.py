"""Capture source: the synthetic camera playing a keyframed motion (``synthetic[:MOTION]``).

Frames carry their ground truth (``Frame.truth``, CONVENTIONS.md keys). Frame
``seq`` (from 0) shows the motion at ``t = seq / fps`` (wrapped when looping),
and ``timestamp_ns = offset_ns + round(seq / fps * 1e9)`` -- a synthetic clock, so
runs are reproducible; ``realtime=True`` additionally paces ``read`` to the fps.
A finite (non-looping) source reports ``SourceState.ENDED`` after the last frame.

``process=True`` renders in a child process, one frame ahead, the way a real
camera delivers frames while the host computes: the renderer's ~4 ms of Python
per frame then does not compete with the estimator for the interpreter lock.
``glovedrv run`` turns it on (``--render-in-process`` turns it off); tests and
``glovedrv render`` render in process.
"""

from __future__ import annotations

import logging
import multiprocessing
import time
from collections.abc import Callable, Mapping
from typing import Any

from glovedrv.errors import UsageError
from glovedrv.interfaces import SourceState
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.render.camera import SyntheticCamera
from glovedrv.render.motion import Motion, load_motion
from glovedrv.render.options import RenderOptions
from glovedrv.types import Frame

log = logging.getLogger(__name__)

DEFAULT_MOTION = "demo"
OPTION_KEYS = ("seed", "noise_sigma", "blur_px", "brightness", "background", "scale", "markers", "aruco", "sleeve")


def _render_worker(conn: Any, hand_data: dict[str, Any], camera_data: dict[str, Any],
                   options: RenderOptions) -> None:
    """Child process: render ``(seq, pose)`` requests until ``None`` or the parent goes away."""
    hand = HandProfile.model_validate(hand_data)
    camera = CameraProfile.model_validate(camera_data)
    cam = SyntheticCamera(hand, camera, options)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        seq, pose = msg
        try:
            res = cam.render(pose, seq)
            conn.send((seq, res.image, res.truth, None))
        except Exception as e:  # noqa: BLE001 - reported to the parent, which stops the source
            conn.send((seq, None, None, f"{type(e).__name__}: {e}"))


class _RenderProcess:
    """A render worker process (spawned, daemonic) and the pipe to it."""

    def __init__(self, hand: HandProfile, camera: CameraProfile, options: RenderOptions) -> None:
        mp = multiprocessing.get_context("spawn")  # never fork a process that has threads
        self.conn, child = mp.Pipe()
        self.proc = mp.Process(target=_render_worker, name="glovedrv-synthetic-render", daemon=True,
                               args=(child, hand.model_dump(mode="json"), camera.model_dump(mode="json"), options))
        self.proc.start()
        child.close()
        self.pending: int | None = None

    def request(self, seq: int, pose: Any) -> None:
        self.conn.send((seq, pose))
        self.pending = seq

    def close(self) -> None:
        try:
            self.conn.send(None)
        except (OSError, ValueError):
            pass
        self.proc.join(2.0)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(1.0)
        self.conn.close()


class SyntheticSource:
    """interfaces.CaptureSource rendering ``motion`` with ``SyntheticCamera``; use as a context manager."""

    def __init__(self, hand: HandProfile, camera: CameraProfile, motion: Motion, *,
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
        self._cam: SyntheticCamera | None = None
        self._process = process
        self._worker: _RenderProcess | None = None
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

    def open(self) -> None:
        self._state = SourceState.OPENING
        if self._process:
            self._worker = _RenderProcess(self.hand, self.camera, self.options)
        else:
            self._cam = SyntheticCamera(self.hand, self.camera, self.options)
        self._seq = 0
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
            wait = self._t0 + seq / self.motion.fps - self._clock()
            if wait > 0:
                self._sleep(min(wait, max(timeout_s, 0.0)))
                if wait > timeout_s:
                    return None
        if self._worker is not None:
            got = self._from_worker(seq, timeout_s)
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
            w.request(seq, self.motion.pose_at(self.time_of(seq)))
        if not w.conn.poll(max(timeout_s, 0.0)):
            if not w.proc.is_alive():
                log.error("%s: the render process died (exit code %s)", self.name, w.proc.exitcode)
                self._state = SourceState.FAILED
            return None
        got_seq, image, truth, error = w.conn.recv()
        if error is not None or got_seq != seq:
            log.error("%s: render process failed on frame %d: %s", self.name, got_seq, error or "out of order")
            self._state = SourceState.FAILED
            return None
        nxt = seq + 1
        if self.loop or nxt < self.motion.frame_count:
            w.request(nxt, self.motion.pose_at(self.time_of(nxt)))  # rendered while this one is used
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


def options_from_settings(settings: Mapping[str, Any]) -> RenderOptions:
    """RenderOptions from ``ctx.settings``: a ``render`` entry (RenderOptions or mapping) and/or flat keys."""
    base = settings.get("render")
    values: dict[str, Any] = {}
    if isinstance(base, RenderOptions):
        values = {k: getattr(base, k) for k in OPTION_KEYS}
    elif isinstance(base, Mapping):
        values = dict(base)
    elif base is not None:
        raise UsageError(f"setting 'render' must be RenderOptions or a mapping, got {type(base).__name__}")
    values.update({k: settings[k] for k in OPTION_KEYS if k in settings})
    unknown = set(values) - set(OPTION_KEYS)
    if unknown:
        raise UsageError(f"unknown render setting {sorted(unknown)[0]!r} (known: {', '.join(OPTION_KEYS)})")
    try:
        return RenderOptions(**values)
    except (TypeError, ValueError) as e:
        raise UsageError(f"synthetic source: {e}") from None


def make_source(spec: str, ctx: Any) -> SyntheticSource:
    """Factory for ``--source synthetic[:MOTION]``: ``spec`` is a motion name or path ('' = demo).

    ``ctx.settings`` may hold render options (see :func:`options_from_settings`), ``loop`` (bool),
    ``realtime`` (bool, pace to the fps), ``offset_ns`` (int, added to every timestamp) and
    ``render_process`` (bool, render in a child process).
    """
    settings: Mapping[str, Any] = getattr(ctx, "settings", {}) or {}
    motion = load_motion(spec or DEFAULT_MOTION, ctx.hand)
    for key in ("loop", "realtime", "render_process"):
        if key in settings and not isinstance(settings[key], bool):
            raise UsageError(f"setting {key!r} must be true or false, got {settings[key]!r}")
    return SyntheticSource(ctx.hand, ctx.camera, motion, options=options_from_settings(settings),
                           loop=bool(settings.get("loop", False)), realtime=bool(settings.get("realtime", False)),
                           offset_ns=int(settings.get("offset_ns", 0)),
                           process=bool(settings.get("render_process", False)))
