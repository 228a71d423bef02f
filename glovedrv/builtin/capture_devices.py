"""Built-in plugin: capture sources for real input -- ``camera``, ``video`` and ``images``.

- ``--source camera`` (the camera profile's ``device``, else index 0), ``camera:1``,
  ``camera:/dev/video2``: a live camera, reopened with backoff when it disappears.
- ``--source video:PATH``: a video file (``loop`` setting: start again at the end).
- ``--source images:DIR`` (or ``images:FILE``): still images in natural sort order.

Settings read from ``ComponentContext.settings``: ``loop`` (bool) for video/images;
``capture`` (mapping of :class:`glovedrv.capture.camera.ReconnectPolicy` fields) for cameras.
See docs/frontend.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from glovedrv.errors import UsageError
from glovedrv.hookspecs import ComponentContext, Register, hookimpl


def _settings(ctx: ComponentContext) -> Mapping[str, Any]:
    return getattr(ctx, "settings", None) or {}


def camera_factory(spec: str, ctx: ComponentContext) -> Any:
    import dataclasses

    from glovedrv.capture.camera import CameraSource, ReconnectPolicy
    from glovedrv.capture.devices import parse_camera_spec

    device = parse_camera_spec(spec if spec else ctx.camera.device)
    raw = _settings(ctx).get("capture") or {}
    if not isinstance(raw, Mapping):
        raise UsageError("setting 'capture' must be a mapping of reconnect options (see docs/frontend.md)")
    known = {f.name for f in dataclasses.fields(ReconnectPolicy)}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise UsageError(f"setting capture.{unknown[0]} is unknown (known: {', '.join(sorted(known))})")
    return CameraSource(device, ctx.camera, policy=ReconnectPolicy(**raw))


def video_factory(spec: str, ctx: ComponentContext) -> Any:
    from glovedrv.capture.video import VideoFileSource

    if not spec:
        raise UsageError("--source video needs a file: video:PATH")
    return VideoFileSource(spec, ctx.camera, loop=bool(_settings(ctx).get("loop", False)))


def images_factory(spec: str, ctx: ComponentContext) -> Any:
    from glovedrv.capture.images import ImageFolderSource

    if not spec:
        raise UsageError("--source images needs a folder: images:DIR")
    return ImageFolderSource(spec, ctx.camera, loop=bool(_settings(ctx).get("loop", False)))


@hookimpl
def glovedrv_register_sources(register: Register) -> None:
    register("camera", camera_factory)
    register("video", video_factory)
    register("images", images_factory)
