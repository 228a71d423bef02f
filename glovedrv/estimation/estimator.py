"""The estimator: one frame's :class:`~glovedrv.types.Features` -> an :class:`~glovedrv.types.Estimate`.

```python
est = Estimator(hand, camera, tables=load_tables(dir, hand))   # built-in strategies
estimate = est.estimate(features)                               # all 20 angles, per-finger source
```

The combiner decides who estimates what. :class:`PlanCombiner` walks a plan of
steps; each step gives one strategy the fingers it selects that no earlier step
answered. The default plan (docs/method.md §4, §9, §7-8)::

    ik            visible fingers
    aspect_table  the thumb, if hidden
    table         hidden long fingers (after the thumb, which gives T)
    hold          anything left (the previous estimate, or a relaxed pose)

A visible finger that ``ik`` declines (its tip far outside the model's reach) is
treated as hidden by later steps. Other strategies (``continuation``, ``shadow``,
...) are added by inserting steps (docs/estimation.md) or by passing a whole
different :class:`~glovedrv.estimation.strategy.Combiner`.
"""

from __future__ import annotations

import logging
import math
import time
import types
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from glovedrv.errors import TableError
from glovedrv.estimation.strategy import (
    Combiner,
    EstimationContext,
    FingerAnswer,
    OcclusionStrategy,
    call_strategies,
)
from glovedrv.estimation.tables import TableSet, load_tables
from glovedrv.joints import FINGERS
from glovedrv.kinematics import HandGeometry
from glovedrv.limits import JointLimits
from glovedrv.pose import WristPose
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.resources import data_path
from glovedrv.types import Estimate, Features, FingerState, MarkerPose

log = logging.getLogger(__name__)

HISTORY_FRAMES = 30  # estimates kept for strategies (continuation needs the recent past)

When = Literal["visible", "hidden", "any"]


@dataclass(frozen=True)
class PlanStep:
    """Give ``strategy`` the fingers (rows of ``fingers``) that are still unanswered and match ``when``."""

    strategy: str
    when: When = "any"
    fingers: tuple[int, ...] = (0, 1, 2, 3, 4)


DEFAULT_PLAN: tuple[PlanStep, ...] = (
    PlanStep("ik", "visible"),
    PlanStep("aspect_table", "hidden", (0,)),
    PlanStep("table", "hidden", (1, 2, 3, 4)),
    PlanStep("hold", "any"),
)


class PlanCombiner:
    """Runs a plan of :class:`PlanStep` s; the default combiner."""

    def __init__(self, plan: Sequence[PlanStep] = DEFAULT_PLAN) -> None:
        self.plan = tuple(plan)

    def reset(self) -> None:
        pass

    def combine(self, ctx: EstimationContext, strategies: Mapping[str, OcclusionStrategy]) -> dict[int, FingerAnswer]:
        answers: dict[int, FingerAnswer] = {}
        declined: set[int] = set()
        visible = ctx.features.tip_visible.tolist()
        live = EstimationContext(ctx.features, ctx.hand, ctx.geom, ctx.camera, types.MappingProxyType(answers),
                                 ctx.history, ctx.tables, ctx.settings, ctx.wrist)  # = replace(ctx, answers=...)
        for step in self.plan:
            strat = strategies.get(step.strategy)
            if strat is None:
                continue
            when = step.when
            if when == "any":
                todo = [i for i in step.fingers if i not in answers]
            else:
                want_vis = when == "visible"
                todo = [i for i in step.fingers if i not in answers
                        and want_vis == (bool(visible[i]) and i not in declined)]
            if not todo:
                continue
            got = strat.estimate(live, todo)
            for i in todo:
                a = got.get(i)
                if a is None:
                    declined.add(i)
                else:
                    answers[i] = a
        return answers


class Estimator:
    """Features -> Estimate with a set of strategies and a combiner (see the module docstring).

    ``strategies``: name -> strategy; None builds the built-ins. ``tables``: a
    :class:`TableSet`, a table-set directory, or None (then hidden fingers are held).
    ``settings``: options for the built-in strategies (docs/estimation.md).
    """

    def __init__(self, hand: HandProfile, camera: CameraProfile,
                 strategies: Mapping[str, OcclusionStrategy] | Sequence[OcclusionStrategy] | None = None,
                 combiner: Combiner | None = None, *, tables: TableSet | str | Path | None = None,
                 settings: Mapping[str, Any] | None = None, history_frames: int = HISTORY_FRAMES) -> None:
        self.hand, self.camera = hand, camera
        self.settings = dict(settings or {})
        self.geom = HandGeometry.from_profile(hand)
        if isinstance(tables, (str, Path)):
            tables = load_tables(tables, hand)
        self.tables = tables
        if strategies is None:
            strategies = builtin_strategies(hand, self.settings)
        if not isinstance(strategies, Mapping):
            strategies = {s.name: s for s in strategies}
        self.strategies: dict[str, OcclusionStrategy] = dict(strategies)
        self.combiner: Combiner = combiner or PlanCombiner()
        self._after: dict[str, OcclusionStrategy] | None = None  # who gets after_frame (first call decides)
        self.history: deque[Estimate] = deque(maxlen=history_frames)
        self.limits = JointLimits.from_profile(hand)
        if self.tables is None:
            log.warning("no table set for hand profile %r: the table strategies cannot answer, so hidden fingers "
                        "come from the posture prior or the temporal strategies where the policy has them, else "
                        "are held (build a set, about a minute: glovedrv tables build --profile %s)",
                        hand.name, hand.name)

    def reset(self) -> None:
        """Forget the history and every strategy's state (new sequence)."""
        self.history.clear()
        self.combiner.reset()
        for s in self.strategies.values():
            s.reset()

    def forget_motion(self) -> None:
        """A cut (glovedrv.temporal.cuts): like :meth:`reset`, but a combiner with a ``forget_motion()``
        (the temporal one) keeps what holds for the same hand and camera (its learnt hand scale)."""
        forget = getattr(self.combiner, "forget_motion", None)
        if not callable(forget):
            self.reset()
            return
        self.history.clear()
        forget()
        for s in self.strategies.values():
            s.reset()

    def after_frame(self) -> None:
        """Call every strategy's optional ``after_frame(history)`` with the history including the last estimate
        (off the latency path in the daemon; answers must not depend on whether it ran)."""
        if not self.history:
            return
        if self._after is None:  # the strategies the combiner can call (all, for a combiner that does not say)
            used = getattr(self.combiner, "used_strategies", None)
            names = used(self.strategies) if callable(used) else tuple(self.strategies)
            self._after = {n: self.strategies[n] for n in names if n in self.strategies}
        call_strategies(self._after, "after_frame", tuple(self.history))
        after = getattr(self.combiner, "after_frame", None)
        if callable(after):
            after()

    def context(self, features: Features, wrist: WristPose | None = None) -> EstimationContext:
        if wrist is None and features.marker is not None:
            wrist = features.marker.wrist()
        return EstimationContext(features, self.hand, self.geom, self.camera, {}, tuple(self.history),
                                 self.tables, self.settings, wrist)

    def estimate(self, features: Features) -> Estimate:
        t0 = time.perf_counter()
        m = features.marker
        wrist = marker_wrist(m) if m is not None else None
        answers = self.combiner.combine(self.context(features, wrist), self.strategies)
        rows = []
        states: dict[str, FingerState] = {}
        vis = features.tip_visible.tolist()
        rest = None
        for i, f in enumerate(FINGERS):
            a = answers.get(i)
            if a is None:  # a combiner that left a finger out: hold it
                if rest is None:
                    rest = self.history[-1].angles_deg if self.history else np.zeros((5, 4))
                rows.append(rest[i].tolist())
                states[f] = FingerState(bool(vis[i]), "hold", 0.0)
            else:
                rows.append(np.asarray(a.angles_deg, dtype=float).tolist())
                c = float(a.confidence)
                states[f] = FingerState(bool(vis[i]), a.source, 0.0 if c < 0.0 else (1.0 if c > 1.0 else c))
        angles = np.array(self.limits.clamp_rows(rows))  # the one clamp of the frame's answers
        est = Estimate(seq=features.seq, timestamp_ns=features.timestamp_ns, hand=self.hand.hand,
                       angles_deg=angles, wrist=wrist, fingers=states,
                       hand_present=m is not None or bool(self.history),
                       timings_ms={"estimate": (time.perf_counter() - t0) * 1e3})
        self.history.append(est)
        return est


def marker_wrist(m: MarkerPose) -> WristPose:
    """``m.wrist()`` (geometry.rotation_to_rpy_deg) in plain Python: the per-frame path; tests compare them.

    With m = diag(1, -1, -1) R: pitch = asin m21, yaw = atan2(-m01, m11), roll = atan2(-m20, m22).
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = m.rotation.tolist()
    pitch = math.asin(min(1.0, max(-1.0, -r21)))
    yaw = math.atan2(-r01, -r11)
    roll = math.atan2(r20, -r22)
    p = m.position_mm.tolist()
    return WristPose((float(p[0]), float(p[1]), float(p[2])),
                     (math.degrees(roll), math.degrees(pitch), math.degrees(yaw)))


def builtin_strategies(hand: HandProfile, settings: Mapping[str, Any] | None = None) -> dict[str, OcclusionStrategy]:
    """The four built-in strategies, built directly (the plugin path builds the same ones)."""
    from glovedrv.estimation.strategies import AspectTableStrategy, HoldStrategy, IKStrategy, TableStrategy

    s = settings or {}
    out: dict[str, OcclusionStrategy] = {}
    for cls in (IKStrategy, AspectTableStrategy, TableStrategy, HoldStrategy):
        obj = cls(hand, s)
        out[obj.name] = obj
    return out


def find_tables(hand: HandProfile, explicit: str | Path | None = None, *,
                profile_dir: str | Path | None = None) -> TableSet | None:
    """The table set for ``hand``: ``explicit`` (must load), else the profile's ``tables`` key
    (relative to ``profile_dir``), else the user store's ``tables/<name>/``, else the built-in
    set shipped for the default profiles (``glovedrv/data/tables/<name>/``). None if none exists."""
    if explicit is not None:
        return load_tables(explicit, hand)
    cands: list[Path] = []
    if hand.tables:
        p = Path(hand.tables).expanduser()
        if p.is_absolute():
            cands.append(p)
        elif profile_dir is not None:  # a relative key without the profile's directory cannot be resolved
            cands.append(Path(profile_dir) / p)
    try:
        from glovedrv.profile.store import ProfileStore

        cands.append(ProfileStore().table_dir(hand.name))
    except Exception:  # noqa: BLE001 - a name the store refuses just has no stored tables
        pass
    cands.append(data_path("tables", hand.name))
    for c in cands:
        if (c / "tables.yaml").is_file():
            try:
                return load_tables(c, hand)
            except TableError as e:
                log.warning("%s", e)
    return None
