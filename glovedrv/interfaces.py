"""What plugins implement: capture sources, feature extractors, occlusion strategies, sinks.

These are structural protocols; a plugin's class need not inherit from them.
Plugins hand factories to the host through the ``glovedrv_register_*`` hooks
(``glovedrv/hookspecs.py``); per-frame work calls the objects directly.
"""

from __future__ import annotations

import enum
from typing import Protocol, runtime_checkable

from glovedrv.types import Estimate, Features, Frame


class SourceState(enum.Enum):
    OPENING = "opening"
    STREAMING = "streaming"
    RECONNECTING = "reconnecting"  # device lost; reopening with backoff
    ENDED = "ended"  # a finite source (video, images, motion) has no more frames
    FAILED = "failed"  # gave up; see last_error
    CLOSED = "closed"


@runtime_checkable
class CaptureSource(Protocol):
    """Yields frames. ``read`` never raises for a lost device: it returns None and
    reports the state; ``open`` raises CaptureError for a source that cannot exist
    (missing file, bad path)."""

    name: str

    @property
    def state(self) -> SourceState: ...

    def open(self) -> None: ...

    def read(self, timeout_s: float = 1.0) -> Frame | None: ...

    def close(self) -> None: ...


@runtime_checkable
class FeatureExtractor(Protocol):
    """Turns one frame into :class:`Features` (marker pose, tips, silhouette)."""

    name: str

    def extract(self, frame: Frame) -> Features: ...

    def reset(self) -> None: ...


@runtime_checkable
class Sink(Protocol):
    """Consumes estimates. ``send`` may raise SinkError; the host isolates and retries.

    ``send`` returns False when the sink deliberately wrote nothing for this estimate (a rate cap);
    None or True count as sent.
    """

    name: str

    def open(self) -> None: ...

    def send(self, estimate: Estimate) -> bool | None: ...

    def close(self) -> None: ...
