"""Inverse kinematics of the hand model: the one home of every solver.

- :mod:`glovedrv.ik.fingers`: the long fingers from a fingertip's camera ray (the 3-D tip on the ray
  where it meets the synergy surface, then the joints in closed form + Newton, or by CCD); the per-frame
  ray casting (:class:`~glovedrv.ik.fingers.RayCaster`) and the finger model with its limits.
- :mod:`glovedrv.ik.thumb`: the thumb from its tip's ray (the tip on the reachable surface, then
  damped least squares or CCD), the thumb to a base-frame point in closed form (IP = k MP), and the
  thumb synergy (eq. 4.6-4.8) the tables use.
- :mod:`glovedrv.ik.points`: any finger to a hand-frame point (shadow space's pattern 4, which has a
  3-D target instead of a ray) with the closed-form solvers above; it only changes frames.

Users: the ``ik`` strategy (:mod:`glovedrv.estimation.strategies`), the temporal strategies
(:mod:`glovedrv.temporal.shadow`) and ``tools/bench_ik.py``. Joint limits, and the thumb's couplings
while its IK clamps, come from :class:`glovedrv.limits.JointLimits`; forward kinematics from
:mod:`glovedrv.kinematics`. Angles are degrees at every function boundary, radians inside.
"""
