"""Built-in plugin: the terminal view sink (``--sink console:``)."""

from __future__ import annotations

from glovedrv.hookspecs import ComponentContext, Register, hookimpl
from glovedrv.sinks.console import ConsoleSink


def make_console_sink(url: str, ctx: ComponentContext) -> ConsoleSink:
    return ConsoleSink(url)


@hookimpl
def glovedrv_register_sinks(register: Register) -> None:
    register("console", make_console_sink)
