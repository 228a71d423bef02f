"""Built-in plugin: the default front end (``glovedrv.features.FrontEnd``), registered as ``default``.

Its settings come from ``ComponentContext.settings["frontend"]`` (a mapping; docs/frontend.md).
"""

from __future__ import annotations

from typing import Any

from glovedrv.hookspecs import ComponentContext, Register, hookimpl


def frontend_factory(ctx: ComponentContext) -> Any:
    from glovedrv.features.frontend import FrontEnd

    settings = (getattr(ctx, "settings", None) or {}).get("frontend")
    return FrontEnd(ctx.hand, ctx.camera, settings)


@hookimpl
def glovedrv_register_feature_extractors(register: Register) -> None:
    register("default", frontend_factory)
