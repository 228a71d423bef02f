"""Built-in occlusion strategies, registered through the same hook as third-party ones.

``ik`` (visible tips), ``aspect_table`` (hidden thumb, §9), ``table`` (hidden long
fingers, §7-8) and ``hold``. Options come from ``ctx.settings["estimation"]``
(docs/estimation.md).
"""

from __future__ import annotations

from glovedrv.hookspecs import ComponentContext, Register, hookimpl


def _factory(name: str):  # type: ignore[no-untyped-def]
    def make(ctx: ComponentContext):  # type: ignore[no-untyped-def]
        from glovedrv.estimation import strategies as s

        cls = {"ik": s.IKStrategy, "aspect_table": s.AspectTableStrategy, "table": s.TableStrategy,
               "hold": s.HoldStrategy}[name]
        return cls(ctx.hand, ctx.settings)

    make.__name__ = f"make_{name}_strategy"
    return make


@hookimpl
def glovedrv_register_occlusion_strategies(register: Register) -> None:
    for name in ("ik", "aspect_table", "table", "hold"):
        register(name, _factory(name))
