"""Hidden fingers over time (docs/method.md §5, §6), the temporal combiner, and the output stage (docs/temporal.md).

- :mod:`~glovedrv.temporal.continuation`: §5 cubic fits of each finger's joint history;
- :mod:`~glovedrv.temporal.shadow`: §6 shadow regions of the phalanges and Table 2.5;
- :mod:`~glovedrv.temporal.strategies`: the ``continuation`` / ``shadow`` occlusion strategies;
- :mod:`~glovedrv.temporal.posture`: the posture prior (beyond the thesis);
- :mod:`~glovedrv.temporal.combiner`: which strategy answers which finger, per frame;
- :mod:`~glovedrv.temporal.filters` and :mod:`~glovedrv.temporal.hold`: One Euro smoothing, hold / no hand.
"""
