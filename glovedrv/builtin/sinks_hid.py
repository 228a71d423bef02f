"""Built-in plugin: the device-facing sinks ``hid:`` (docs/hid.md) and ``opengloves:`` (docs/opengloves.md)."""

from __future__ import annotations

from typing import Any

from glovedrv.hookspecs import Register, hookimpl


def make_hid_sink(url: str, ctx: Any) -> Any:
    """``hid:uhid``, ``hid:hidapi:VID:PID[:SERIAL]``, ``hid:file:PATH``."""
    from glovedrv.sinks.hid.sink import make_hid_sink as factory

    return factory(url, ctx)


def make_og_sink(url: str, ctx: Any) -> Any:
    """``opengloves:PATH`` (serial port / pty / file / FIFO), ``opengloves:pty:LINK``, ``opengloves:pipe:HAND``."""
    from glovedrv.sinks.opengloves import make_og_sink as factory

    return factory(url, ctx)


@hookimpl
def glovedrv_register_sinks(register: Register) -> None:
    register("hid", make_hid_sink)
    register("opengloves", make_og_sink)
