"""Built-in temporal occlusion strategies (docs/temporal.md).

- ``continuation`` (§5) and ``shadow`` (§6, Table 2.5) with the profile's ``temporal`` settings
  (thesis-faithful by default);
- ``continuation_plus`` and ``shadow_plus``: the same with
  :func:`glovedrv.temporal.strategies.plus_settings` (observed-only history, palm and own-phalanx
  occluders, no pattern-4 ray); their answers still say ``source: continuation`` / ``shadow``;
- ``posture``: the posture prior (:mod:`glovedrv.temporal.posture`), blended with the table's equal
  split where the prior is sparse; saturated fists go to the table's fist prior (hidden fingers never seen
  since the last cut on the table's reading alone, the combiner's ``NEVER_SEEN`` setting).

Registered through ``glovedrv_register_occlusion_strategies`` like any third-party plugin. The
combiner that chooses between them per finger and frame is
:class:`glovedrv.temporal.combiner.TemporalCombiner` (policies ``thesis`` and ``best``).
"""

from __future__ import annotations

from typing import Any

from glovedrv.hookspecs import ComponentContext, Register, hookimpl


def continuation(ctx: ComponentContext) -> Any:
    from glovedrv.temporal.strategies import ContinuationStrategy

    return ContinuationStrategy(ctx.hand)


def shadow(ctx: ComponentContext) -> Any:
    from glovedrv.temporal.strategies import ShadowStrategy

    return ShadowStrategy(ctx.hand, ctx.camera)


def continuation_plus(ctx: ComponentContext) -> Any:
    from glovedrv.temporal.strategies import ContinuationStrategy, plus_settings

    return ContinuationStrategy(ctx.hand, plus_settings(ctx.hand)[0], name="continuation_plus")


def shadow_plus(ctx: ComponentContext) -> Any:
    from glovedrv.temporal.strategies import ShadowStrategy, plus_settings

    co, sh = plus_settings(ctx.hand)
    return ShadowStrategy(ctx.hand, ctx.camera, settings=co, shadow_settings=sh, name="shadow_plus")


def posture(ctx: ComponentContext) -> Any:
    from glovedrv.estimation.strategies import TableStrategy
    from glovedrv.temporal.posture import PostureStrategy

    # the model is loaded from the cache, or built in the background on first use (the table answers
    # meanwhile); where the prior is sparse it blends with the table's equal split
    model = ctx.settings.get("posture_model") if hasattr(ctx.settings, "get") else None
    return PostureStrategy(ctx.hand, model, camera=ctx.camera, fallback=TableStrategy(ctx.hand, ctx.settings))


def out_of_view(ctx: ComponentContext) -> Any:
    from glovedrv.temporal.out_of_view import OutOfViewStrategy

    return OutOfViewStrategy(ctx.hand, ctx.camera)


def outline(ctx: ComponentContext) -> Any:
    from glovedrv.temporal.outline import OutlineStrategy

    return OutlineStrategy(ctx.hand, ctx.camera)


FACTORIES = {"out_of_view": out_of_view, "outline": outline, "continuation": continuation, "shadow": shadow,
             "continuation_plus": continuation_plus, "shadow_plus": shadow_plus, "posture": posture}


@hookimpl
def glovedrv_register_occlusion_strategies(register: Register) -> None:
    for name, factory in FACTORIES.items():
        register(name, factory)
