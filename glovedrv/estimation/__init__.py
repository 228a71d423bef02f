"""Pose estimation: IK for visible fingers, generated tables for hidden ones (docs/estimation.md).

The strategies are plugins (:mod:`glovedrv.estimation.strategies`); the one path from a frame to an
estimate is :mod:`glovedrv.pipeline`::

    from glovedrv.pipeline import build_pipeline
    from glovedrv.plugins import collect, get_plugin_manager

    pipe = build_pipeline(ComponentContext(hand, camera, {"policy": "best"}), collect(get_plugin_manager()))
    estimate = pipe.process(frame)      # types.Estimate: 20 angles + per-finger source/confidence
"""

from glovedrv.estimation.strategy import Combiner, EstimationContext, FingerAnswer, OcclusionStrategy
from glovedrv.estimation.tables import TableSet, TableStack, find_tables, load_tables, save_tables

__all__ = [
    "Combiner",
    "EstimationContext",
    "FingerAnswer",
    "OcclusionStrategy",
    "TableSet",
    "TableStack",
    "find_tables",
    "load_tables",
    "save_tables",
]
