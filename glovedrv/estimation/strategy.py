"""The occlusion-strategy interface: what a strategy gets, what it answers.

A *strategy* estimates some fingers of one frame. The estimator's *combiner*
decides which strategy runs for which fingers, in which order; each strategy
sees the answers given so far this frame (``ctx.answers``), so a hidden-finger
strategy can subtract the flexion of the fingers IK already solved.

Strategies are plugins (hook ``glovedrv_register_occlusion_strategies``); the
built-in ones are ``ik``, ``table``, ``aspect_table`` and ``hold``
(``glovedrv/estimation/strategies.py``). See docs/estimation.md.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from glovedrv.estimation.tables import TableSet
    from glovedrv.kinematics import HandGeometry
    from glovedrv.pose import WristPose
    from glovedrv.profile.models import CameraProfile, HandProfile
    from glovedrv.types import Estimate, Features

FingerAngles = npt.NDArray[np.float64]  # (4,) degrees, one finger's joints in the joint order of docs/conventions.md


Why = Literal["", "visible", "recent", "held", "stale", "silhouette", "fallback"]
"""The combiner's group that answered a finger (docs/temporal.md); ``""`` before the combiner has placed it."""


@dataclass(frozen=True)
class BeyondBorder:
    """The part of a long finger that reaches past the image border (an out-of-view answer): its length along
    the finger, its area (2 x the finger's radius x the length) and the image height it would add."""

    length_mm: float
    area_mm2: float
    height_px: float


@dataclass(frozen=True)
class FingerAnswer:
    """One finger's answer from one strategy.

    ``angles_deg``: (4,) degrees in the finger's joint order (thumb:
    cm_palmar, cm_radial, mp, ip; others: mp_flex, mp_abd, pip, dip). The
    estimator clamps them to the profile's limits afterwards.

    What later steps decide on has a typed field: ``why``, the combiner's group that answered (set by the
    combiner); ``total_flexion_pt``, the four-finger total flexion (0..400 pt) a table answer was read at
    (the posture prior's saturation rule reads it); ``thumb_total_deg``, the thumb's total angle an aspect-table
    answer was read at (the grasp prior ``aspect_prior`` reads it); ``beyond_border``, the part of an
    out-of-view finger past the image border (the combiner grows the silhouette by it).
    ``extra`` is free-form diagnostics (e.g. ``goal_base_mm``: the 3-D point IK aimed at, hand frame;
    ``residual_px``) for logs, tests and plugins; nothing in glovedrv decides on it.
    """

    angles_deg: FingerAngles
    source: str
    confidence: float  # 0..1
    extra: Mapping[str, Any] = field(default_factory=dict)
    why: Why = ""
    total_flexion_pt: float | None = None
    thumb_total_deg: float | None = None
    beyond_border: BeyondBorder | None = None


@dataclass(frozen=True)
class EstimationContext:
    """Everything a strategy may read for one frame (read-only).

    ``answers``: fingers already solved this frame, by row in FINGERS order
    (0 thumb .. 4 little). ``history``: recent past estimates, newest last.
    ``tables``: the profile's table set, or None when none was found.
    ``settings``: the run's :class:`~glovedrv.settings.Settings`.
    ``wrist``: the marker's pose as roll / pitch / yaw (the estimator fills it once per
    frame; None when no marker was seen or the context was built without it --
    :func:`wrist_of` then derives it).
    ``never_seen``: hidden fingers (rows) whose tips were not seen since the start or the last cut;
    the temporal combiner sets it for its stale group (empty otherwise).
    ``strategies``: the pipeline's strategies by name (those registered through
    ``glovedrv_register_occlusion_strategies``, the mapping the combiner runs), for a strategy that leans on
    another (the posture prior on ``table``); empty when the context was built outside a pipeline.
    """

    features: Features
    hand: HandProfile
    geom: HandGeometry
    camera: CameraProfile
    answers: Mapping[int, FingerAnswer]
    history: Sequence[Estimate]
    tables: TableSet | None
    settings: Any = None  # glovedrv.settings.Settings
    wrist: WristPose | None = None
    never_seen: frozenset[int] = frozenset()
    strategies: Mapping[str, OcclusionStrategy] = field(default_factory=dict)


def wrist_of(ctx: EstimationContext) -> WristPose | None:
    """The frame's wrist pose: ``ctx.wrist``, else derived from the marker (None without one)."""
    if ctx.wrist is not None:
        return ctx.wrist
    m = ctx.features.marker
    return m.wrist() if m is not None else None


@runtime_checkable
class OcclusionStrategy(Protocol):
    """Estimates some fingers of one frame.

    ``estimate`` returns answers only for the fingers it could estimate (a
    subset of ``fingers``); the combiner gives the others to the next strategy.
    ``reset`` forgets any per-sequence state (called on a new sequence / lost hand).

    Optional methods, called when a strategy has them (:func:`call_strategies`): ``warm_up()`` (make
    ready now, batch use), ``prebuild()`` (the daemon, before streaming) and ``after_frame(history)``
    -- ``history`` the estimator's past estimates with this frame's last, called once the frame's
    output is out (the daemon: after its datagrams were sent), for work the next frame can use
    (history ingest, caches keyed by this frame). A strategy must answer the same whether or not
    ``after_frame`` ran.
    """

    name: str

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]: ...

    def reset(self) -> None: ...


def call_strategies(strategies: Mapping[str, Any], method: str, *args: Any) -> None:
    """Call ``method(*args)`` on every strategy that has it (through an :class:`IsolatedStrategy` wrapper);
    one that raises is logged with its name and the others still run (its own fallback answers later)."""
    for name, strat in strategies.items():
        fn = getattr(getattr(strat, "inner", strat), method, None)
        if callable(fn):
            try:
                fn(*args)
            except Exception as e:  # noqa: BLE001 - isolate a plugin's bug from the stream
                log.error("occlusion strategy %r: %s() failed: %s: %s", name, method, type(e).__name__, e)


@runtime_checkable
class Combiner(Protocol):
    """Decides which strategy estimates which finger, and merges their answers.

    ``combine`` gets the frame's base context (``answers`` empty) and the
    strategies by name; it returns answers for as many of the five fingers as
    it can (the estimator holds the rest). Use ``dataclasses.replace(ctx,
    answers=...)`` to pass the answers so far on to the next strategy.
    """

    def combine(self, ctx: EstimationContext, strategies: Mapping[str, OcclusionStrategy]) -> dict[int, FingerAnswer]:
        ...

    def reset(self) -> None: ...
