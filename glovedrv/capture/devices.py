"""Finding cameras: the device spec of ``--source camera:...``, a quick probe, the list of cameras.

- :func:`parse_camera_spec`: ``"0"`` -> 0, ``"/dev/video2"`` -> the path, ``rtsp://...`` -> the URL;
  anything else is a :class:`~glovedrv.errors.UsageError` ("not an index or a device path").
- :func:`probe_camera`: fails fast (one-line :class:`~glovedrv.errors.CaptureError`) when the device
  is not there, before the daemon loads any model; OpenCV's own warnings are silenced meanwhile.
- :func:`list_cameras`: the cameras this machine has (``glovedrv cameras``): index, name and the
  resolutions among :data:`COMMON_RESOLUTIONS` the driver accepts.

On Linux cameras are the V4L2 nodes ``/dev/videoN`` (name from sysfs); elsewhere the first
:data:`MAX_INDEX_PROBED` indices are opened one by one.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from glovedrv.errors import CaptureError, UsageError

log = logging.getLogger(__name__)

COMMON_RESOLUTIONS: tuple[tuple[int, int], ...] = ((320, 240), (640, 480), (800, 600), (1280, 720), (1920, 1080))
MAX_INDEX_PROBED = 4
HINT = "`glovedrv cameras` lists the cameras; `--source synthetic` plays the synthetic demo instead"
_VIDEO_NODE = re.compile(r"^video(\d+)$")


@dataclass(frozen=True)
class CameraInfo:
    """One camera: ``index`` for ``camera:INDEX``, its ``path`` (Linux), ``name``, accepted resolutions."""

    index: int
    path: str | None
    name: str
    resolutions: tuple[tuple[int, int], ...]


def parse_camera_spec(spec: str | int | None) -> int | str:
    """The device of ``camera:SPEC``: an index, a path (``/dev/video0``, a file) or a stream URL."""
    if spec is None or spec == "":
        return 0
    if isinstance(spec, int) and not isinstance(spec, bool):
        if spec < 0:
            raise UsageError(f"camera index {spec}: must be >= 0")
        return spec
    s = str(spec).strip()
    if s.isdigit():
        return int(s)
    if s.startswith(("/", "./", "~")) or "://" in s:
        return os.path.expanduser(s)
    raise UsageError(f"--source camera:{s}: not an index or a device path (use camera:0 or camera:/dev/video0; "
                     f"{HINT})")


@contextlib.contextmanager
def opencv_quiet() -> Iterator[None]:
    """Silence OpenCV's native log (``[ WARN:0] ... can't open camera by index``) inside the block."""
    import cv2

    try:
        old = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    except AttributeError:  # pragma: no cover - an OpenCV build without the logging module
        yield
        return
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(old)


def _linux() -> bool:
    return sys.platform.startswith("linux")


def _node_name(index: int) -> str:
    try:
        return Path(f"/sys/class/video4linux/video{index}/name").read_text(encoding="utf-8").strip()
    except OSError:
        return ""


def video_nodes(dev_dir: str = "/dev") -> list[tuple[int, str]]:
    """(index, path) of every ``/dev/videoN``, by index."""
    try:
        names = os.listdir(dev_dir)
    except OSError:
        return []
    found = [(int(m.group(1)), os.path.join(dev_dir, n)) for n in names if (m := _VIDEO_NODE.match(n))]
    return sorted(found)


def default_factory(device: int | str) -> Any:
    """cv2.VideoCapture; a V4L2 device path goes to the V4L2 backend (CAP_ANY would try FFmpeg first)."""
    import cv2

    if isinstance(device, str) and device.startswith("/dev/video"):
        return cv2.VideoCapture(device, cv2.CAP_V4L2)
    return cv2.VideoCapture(device)


def _open(device: int | str) -> Any:
    with opencv_quiet():
        return default_factory(device)


def probe_camera(device: int | str, opener: Callable[[int | str], Any] | None = None) -> None:
    """Raise :class:`CaptureError` (one line, naming the device) when ``device`` is surely not there.

    Cheap: on Linux an index or ``/dev/`` path whose node does not exist fails without opening
    anything; otherwise the device is opened once and released (no frame is read).
    """
    path = f"/dev/video{device}" if isinstance(device, int) and _linux() else device
    if isinstance(path, str) and path.startswith("/dev/"):
        if not os.path.exists(path):
            raise CaptureError(f"camera {device}: no such device ({path} does not exist; is the camera plugged "
                               f"in? {HINT})")
        return  # it exists: CameraSource.open() reports a busy or unreadable device itself
    cap = (opener or _open)(device)
    try:
        ok = cap is not None and cap.isOpened()
    finally:
        if cap is not None:
            with opencv_quiet():
                cap.release()
    if not ok:
        raise CaptureError(f"camera {device}: cannot be opened (is it connected, and not in use by another "
                           f"program? {HINT})")


def _resolutions(cap: Any) -> tuple[tuple[int, int], ...]:
    import cv2

    got: list[tuple[int, int]] = []
    for w, h in COMMON_RESOLUTIONS:
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, w)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, h)
        wh = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        if wh[0] > 0 and wh[1] > 0 and wh not in got:
            got.append(wh)
    return tuple(sorted(got))


def list_cameras(opener: Callable[[int | str], Any] | None = None,
                 nodes: Callable[[], list[tuple[int, str]]] | None = None) -> list[CameraInfo]:
    """Every camera that opens; on Linux only the ``/dev/videoN`` nodes are tried."""
    opener = opener or _open
    candidates: list[tuple[int, str | None]] = list((nodes or video_nodes)()) if _linux() else \
        [(i, None) for i in range(MAX_INDEX_PROBED)]
    out: list[CameraInfo] = []
    for index, path in candidates:
        cap = opener(path if path is not None else index)
        try:
            if cap is None or not cap.isOpened():
                continue  # e.g. a V4L2 metadata node, not a capture device
            with opencv_quiet():
                res = _resolutions(cap)
        finally:
            if cap is not None:
                with opencv_quiet():
                    cap.release()
        out.append(CameraInfo(index, path, _node_name(index) if path else "", res))
    return out
