"""Built-in plugin: the ``synthetic`` capture source (the synthetic camera playing a motion).

``--source synthetic`` plays the ``demo`` motion; ``synthetic:NAME`` a built-in or user
motion, ``synthetic:PATH.yaml`` a motion file (docs/renderer.md).
"""

from __future__ import annotations

from typing import Any

from glovedrv.hookspecs import ComponentContext, Register, hookimpl


def factory(spec: str, ctx: ComponentContext) -> Any:
    from glovedrv.capture.synthetic import make_source  # imported on use: start-up stays light

    return make_source(spec, ctx)


@hookimpl
def glovedrv_register_sources(register: Register) -> None:
    register("synthetic", factory)
