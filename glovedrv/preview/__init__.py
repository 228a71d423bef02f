"""The live view in the browser: camera image with overlays, 3D hand, angle plots, statistics (docs/preview.md).

``glovedrv run --preview [PORT]`` and ``glovedrv preview`` serve it at ``http://127.0.0.1:PORT/``
(default port :data:`DEFAULT_PORT`); the setup wizard uses the same page for its camera steps.
"""

from __future__ import annotations

import contextlib
from typing import Any

from glovedrv.preview.hub import Click, PreviewHub
from glovedrv.preview.live import DaemonPreview
from glovedrv.preview.server import DEFAULT_PORT, PreviewError, PreviewServer

__all__ = ["DEFAULT_PORT", "Click", "DaemonPreview", "PreviewError", "PreviewHub", "PreviewServer", "open_preview"]


def open_preview(daemon: Any, port: int = DEFAULT_PORT, **live: Any) -> tuple[contextlib.ExitStack, str]:
    """Start the server on ``port`` and feed it from ``daemon`` (a frame observer); returns (what to close, URL).

    ``live`` goes to :class:`DaemonPreview` (``image_fps``). Close the stack after the daemon stopped.
    """
    stack = contextlib.ExitStack()
    try:
        srv = stack.enter_context(PreviewServer(port))
        daemon.add_observer(stack.enter_context(DaemonPreview(srv.hub, **live)))
    except BaseException:
        stack.close()
        raise
    return stack, srv.url
