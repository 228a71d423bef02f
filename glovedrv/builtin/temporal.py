"""Built-in temporal occlusion strategies: ``continuation`` (§5), ``shadow`` (§6), ``posture`` (prior).

Registered through ``glovedrv_register_occlusion_strategies`` like any third-party plugin. The
combiner that chooses between them per finger and frame is :class:`glovedrv.temporal.combiner.TemporalCombiner`
(docs/temporal.md).
"""

from __future__ import annotations

from typing import Any

from glovedrv.hookspecs import ComponentContext, Register, hookimpl


def _continuation(ctx: ComponentContext) -> Any:
    from glovedrv.temporal.strategies import ContinuationStrategy

    return ContinuationStrategy(ctx.hand)


def _shadow(ctx: ComponentContext) -> Any:
    from glovedrv.temporal.strategies import ShadowStrategy

    return ShadowStrategy(ctx.hand, ctx.camera)


def _posture(ctx: ComponentContext) -> Any:
    from glovedrv.temporal.posture import PostureStrategy

    return PostureStrategy(ctx.hand, camera=ctx.camera)  # its model is built / loaded on first use


@hookimpl
def glovedrv_register_occlusion_strategies(register: Register) -> None:
    register("continuation", _continuation)
    register("shadow", _shadow)
    register("posture", _posture)
