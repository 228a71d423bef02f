"""Capture source: a video file read with OpenCV (``video:PATH``).

``open`` raises :class:`~glovedrv.errors.CaptureError` for a missing or undecodable file and
for a video whose frame size differs from the camera profile's (its intrinsics would not
apply). Frames of a wrong type, and failed reads before the file's frame count (corrupt frames),
are skipped and counted (``skipped``), never raised. Timestamps are
the frame index over the video's fps (the camera profile's when the file has none).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2

from glovedrv.capture.images import frame_problem
from glovedrv.errors import CaptureError
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.interfaces import SourceState
from glovedrv.profile.models import CameraProfile
from glovedrv.types import Frame

log = logging.getLogger(__name__)

MAX_CONSECUTIVE_SKIPS = 50  # then the file is taken as ended (corrupt tail)


class VideoFileSource:
    """interfaces.CaptureSource over a video file; ``loop=True`` restarts it at the end."""

    def __init__(self, path: str | Path, camera: CameraProfile | None = None, *, loop: bool = False,
                 fps: float | None = None, capture_factory: Callable[[str], Any] = cv2.VideoCapture) -> None:
        self.path = Path(path).expanduser()
        self.name = f"video:{path}"
        self.camera = camera
        self.loop = loop
        self._fps_override = fps
        self.fps = 30.0
        self.skipped = 0
        self._factory = capture_factory
        self._cap: Any = None
        self._index = 0  # frames read so far (with skipped ones and loops): the timestamp clock
        self._seq = 0
        self._frame_count = 0
        self._state = SourceState.CLOSED

    @property
    def state(self) -> SourceState:
        return self._state

    def open(self) -> None:
        self._state = SourceState.OPENING
        if not self.path.is_file():
            self._state = SourceState.FAILED
            raise CaptureError(f"video {self.path}: no such file")
        cap = self._factory(str(self.path))
        if not cap.isOpened():
            cap.release()
            self._state = SourceState.FAILED
            raise CaptureError(f"video {self.path}: OpenCV cannot decode this file (is it a video? try ffmpeg -i)")
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if self.camera is not None and w > 0 and (w, h) != (self.camera.width, self.camera.height):
            cap.release()
            self._state = SourceState.FAILED
            raise CaptureError(f"video {self.path}: frames are {w}x{h} but camera profile {self.camera.name!r} is "
                               f"{self.camera.width}x{self.camera.height} (pass --camera with a matching profile)")
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self._frame_count = n if 0 < n < 10**9 else 0  # 0 = unknown: a failed read is the end
        self.fps = float(self._fps_override or (fps if 0 < fps < 1000 else (self.camera.fps if self.camera else 30.0)))
        self._cap = cap
        self._index = 0
        self._seq = 0
        self._state = SourceState.STREAMING
        log.info("%s: %dx%d at %.2f fps", self.name, w, h, self.fps)

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        if self._state is not SourceState.STREAMING or self._cap is None:
            return None
        size = (self.camera.width, self.camera.height) if self.camera is not None else None
        skips = 0
        while True:
            ok, img = self._cap.read()
            if (not ok or img is None) and self._index + 1 < self._frame_count:
                # a corrupt frame before the end: skip it rather than end the stream
                self.skipped += 1
                skips += 1
                self._index += 1
                log.warning("%s: frame %d cannot be decoded; skipped", self.name, self._index - 1)
                if skips < MAX_CONSECUTIVE_SKIPS:
                    continue
            if not ok or img is None:
                if self.loop and self._seq > 0 and self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0):
                    ok, img = self._cap.read()
                if not ok or img is None:
                    self._state = SourceState.ENDED
                    return None
            idx = self._index
            self._index += 1
            problem = frame_problem(img, size)
            if problem:
                self.skipped += 1
                skips += 1
                log.warning("%s: skipping frame %d: %s", self.name, idx, problem)
                if skips >= MAX_CONSECUTIVE_SKIPS:
                    self._state = SourceState.ENDED
                    return None
                continue
            frame = Frame(image=img, seq=self._seq, timestamp_ns=int(round(idx * 1e9 / self.fps)), source=self.name)
            self._seq += 1
            return frame

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        self._state = SourceState.CLOSED

    def __enter__(self) -> VideoFileSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def video_factory(spec: str, ctx: Any) -> VideoFileSource:
    """SourceFactory for ``--source video:PATH`` (setting ``loop``: start again at the end)."""
    from glovedrv.errors import UsageError

    if not spec:
        raise UsageError("--source video needs a file: video:PATH")
    return VideoFileSource(spec, ctx.camera, loop=ctx.settings.loop)


@hookimpl
def glovedrv_register_sources(register: Register) -> None:
    """Built-in plugin: ``--source video:PATH``."""
    register("video", video_factory)
