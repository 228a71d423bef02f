"""What the preview page shows, and who is watching: the newest JPEG, the newest state, the clicks.

Producers (the daemon's preview worker, the setup wizard) call :meth:`PreviewHub.publish_image`
and :meth:`PreviewHub.publish_state`; both return at once and do nothing when no page asks for
that stream (``image_watchers`` / ``state_watchers`` are 0), so an unwatched preview costs
nothing. The HTTP handlers (:mod:`glovedrv.preview.server`) wait for the next item with
:meth:`PreviewHub.wait_newer`; a slow page only ever gets the
newest one. Clicks on the page's image arrive through :meth:`PreviewHub.post_click` and are taken
with :meth:`PreviewHub.wait_click`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import cv2

from glovedrv.types import BGRBuffer

log = logging.getLogger(__name__)

JPEG_QUALITY = 80
POLL_WATCH_S = 2.0  # a GET /state.json counts as a state watcher for this long


@dataclass(frozen=True)
class Click:
    """A click on the page's image, in image pixels (the image as published, before any page scaling)."""

    x_px: float
    y_px: float
    finger: str | None = None  # the finger the page had selected (colour picking), if any
    action: str = "click"  # "click", or a button's name ("done")


def finite_json(obj: Any) -> bytes:
    """``obj`` as compact JSON; NaN / inf (never valid JSON) become null."""

    def clean(v: Any) -> Any:
        if isinstance(v, float):
            return v if math.isfinite(v) else None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(obj), separators=(",", ":"), allow_nan=False).encode()


class PreviewHub:
    """Latest-wins hand-off between the producers and any number of page connections."""

    def __init__(self, *, jpeg_quality: int = JPEG_QUALITY) -> None:
        self._cond = threading.Condition()
        self.jpeg_quality = int(jpeg_quality)
        self._latest: dict[str, tuple[int, bytes]] = {"image": (0, b""), "state": (0, b"{}")}  # (number, data)
        self._image_watchers = 0
        self._state_watchers = 0
        self._polled_ns = 0
        self._clicks: deque[Click] = deque(maxlen=64)
        self._closed = False
        self.images_encoded = 0
        self.states_built = 0

    # ------------------------------------------------------------ who is watching

    @property
    def image_watchers(self) -> int:
        return self._image_watchers

    @property
    def state_watchers(self) -> int:
        """Open event streams, plus one while /state.json was polled in the last ``POLL_WATCH_S``."""
        polled = self._polled_ns and time.monotonic_ns() - self._polled_ns < POLL_WATCH_S * 1e9
        return self._state_watchers + (1 if polled else 0)

    @property
    def watched(self) -> bool:
        return bool(self._image_watchers or self.state_watchers)

    @contextlib.contextmanager
    def watching(self, kind: str) -> Iterator[None]:
        """Count one page connection of ``kind`` ("image" or "state") while the block runs."""
        attr = "_image_watchers" if kind == "image" else "_state_watchers"
        with self._cond:
            setattr(self, attr, getattr(self, attr) + 1)
            self._cond.notify_all()
        try:
            yield
        finally:
            with self._cond:
                setattr(self, attr, getattr(self, attr) - 1)

    def wait_watched(self, timeout_s: float | None = None) -> bool:
        """Wait until a page connects (tests and benchmarks use it instead of sleeping)."""
        with self._cond:
            return self._cond.wait_for(lambda: self.watched or self._closed, timeout_s) and not self._closed

    # ------------------------------------------------------------ producers

    def publish_image(self, image: BGRBuffer) -> bool:
        """JPEG-encode ``image`` for the page, if an image stream is open; returns whether it did."""
        if not self._image_watchers or self._closed:
            return False
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            log.warning("preview: JPEG encoding of a %s image failed", image.shape)
            return False
        with self._cond:
            self._latest["image"] = (self._latest["image"][0] + 1, buf.tobytes())
            self.images_encoded += 1
            self._cond.notify_all()
        return True

    def publish_state(self, state: dict[str, Any]) -> bool:
        """Send ``state`` (a JSON-able dict) to the page, if one listens; returns whether it did."""
        if not self.state_watchers or self._closed:
            return False
        data = finite_json(state)
        with self._cond:
            self._latest["state"] = (self._latest["state"][0] + 1, data)
            self.states_built += 1
            self._cond.notify_all()
        return True

    # ------------------------------------------------------------ consumers (HTTP handlers)

    def wait_newer(self, kind: str, after_id: int, timeout_s: float) -> tuple[int, bytes] | None:
        """The newest ``kind`` ("image": a JPEG, "state": JSON) once its number is above ``after_id``;
        None on timeout or close."""
        with self._cond:
            self._cond.wait_for(lambda: self._latest[kind][0] > after_id or self._closed, timeout_s)
            got = self._latest[kind]
            return None if self._closed or got[0] <= after_id else got

    def latest_state(self) -> bytes:
        """The last state sent (a poll also marks the state as watched for ``POLL_WATCH_S``)."""
        self._polled_ns = time.monotonic_ns()
        return self._latest["state"][1]

    # ------------------------------------------------------------ clicks

    def post_click(self, click: Click) -> None:
        with self._cond:
            self._clicks.append(click)
            self._cond.notify_all()

    def wait_click(self, timeout_s: float | None) -> Click | None:
        """The oldest click not taken yet, waiting up to ``timeout_s``; None on timeout or close."""
        with self._cond:
            self._cond.wait_for(lambda: self._clicks or self._closed, timeout_s)
            return self._clicks.popleft() if self._clicks else None

    def click_waiting(self, timeout_s: float | None) -> bool:
        """Wait up to ``timeout_s`` for a click (without taking it); True when one is waiting."""
        with self._cond:
            return bool(self._cond.wait_for(lambda: self._clicks or self._closed, timeout_s)) and bool(self._clicks)

    # ------------------------------------------------------------ lifecycle

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Wake every waiting connection so it ends."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
