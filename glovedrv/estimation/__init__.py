"""Pose estimation: IK for visible fingers, generated tables for hidden ones (docs/estimation.md).

```python
from glovedrv.estimation import Estimator, find_tables
est = Estimator(hand, camera, tables=find_tables(hand))
estimate = est.estimate(features)      # types.Estimate: 20 angles + per-finger source/confidence
```
"""

from glovedrv.estimation.estimator import DEFAULT_PLAN, Estimator, PlanCombiner, PlanStep, find_tables
from glovedrv.estimation.strategy import Combiner, EstimationContext, FingerAnswer, OcclusionStrategy
from glovedrv.estimation.tables import TableSet, TableStack, load_tables, save_tables

__all__ = [
    "DEFAULT_PLAN",
    "Combiner",
    "EstimationContext",
    "Estimator",
    "FingerAnswer",
    "OcclusionStrategy",
    "PlanCombiner",
    "PlanStep",
    "TableSet",
    "TableStack",
    "find_tables",
    "load_tables",
    "save_tables",
]
