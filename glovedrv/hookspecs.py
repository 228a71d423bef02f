"""Every hook glovedrv calls, prefixed ``glovedrv_`` (see docs/plugins.md).

Components are collected at start-up through *register-callback* hooks: the
host passes ``register(name, factory)``; the plugin calls it once per component
it provides. Per-frame work then calls the built objects directly, never
through pluggy. Built-in components are plugins too (each module holds its ``@hookimpl``),
registered through exactly these hooks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import pluggy

from glovedrv.settings import Settings

if TYPE_CHECKING:
    from glovedrv.interfaces import CaptureSource, FeatureExtractor, Sink
    from glovedrv.profile.models import CameraProfile, HandProfile

PROJECT = "glovedrv"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@dataclass(frozen=True)
class ComponentContext:
    """What a component factory gets: the active profiles and the run's :class:`~glovedrv.settings.Settings`
    (a mapping is converted with :meth:`Settings.from_mapping`)."""

    hand: HandProfile
    camera: CameraProfile
    settings: Settings = field(default_factory=Settings)

    def __post_init__(self) -> None:
        if not isinstance(self.settings, Settings):
            object.__setattr__(self, "settings", Settings.from_mapping(self.settings or {}))


SourceFactory = Callable[[str, ComponentContext], "CaptureSource"]  # (spec after "scheme:", ctx)
SinkFactory = Callable[[str, ComponentContext], "Sink"]  # (full sink URL, ctx)
ExtractorFactory = Callable[[ComponentContext], "FeatureExtractor"]
StrategyFactory = Callable[[ComponentContext], Any]  # -> an occlusion strategy (glovedrv.estimation)
# a policy: a glovedrv.temporal.combiner.CombinerPolicy, or a factory (ctx) -> glovedrv.estimation.strategy.Combiner
Policy = Any
Register = Callable[[str, Any], None]


# ---------------------------------------------------------------- registration (start-up)

@hookspec
def glovedrv_register_sources(register: Register) -> None:
    """Register capture sources: ``register(scheme, factory)``.

    Called once at start-up, before any source is opened. ``scheme`` is the part
    of ``--source`` before the first ``:`` (``synthetic``, ``camera``, ``video``,
    ``images``); ``factory(spec, ctx)`` gets the rest of the string and returns a
    :class:`~glovedrv.interfaces.CaptureSource` (not yet opened).

    :param register: callback taking ``(scheme: str, factory: SourceFactory)``.
    """


@hookspec
def glovedrv_register_sinks(register: Register) -> None:
    """Register output sinks: ``register(scheme, factory)``.

    Called once at start-up. ``scheme`` is the URL scheme of ``--sink``
    (``udp``, ``osc``, ``hid``, ``opengloves``); ``factory(url, ctx)`` returns a
    :class:`~glovedrv.interfaces.Sink` (not yet opened).

    :param register: callback taking ``(scheme: str, factory: SinkFactory)``.
    """


@hookspec
def glovedrv_register_feature_extractors(register: Register) -> None:
    """Register front ends that turn frames into features: ``register(name, factory)``.

    Called once at start-up; ``factory(ctx)`` returns a
    :class:`~glovedrv.interfaces.FeatureExtractor`.

    :param register: callback taking ``(name: str, factory: ExtractorFactory)``.
    """


@hookspec
def glovedrv_register_occlusion_strategies(register: Register) -> None:
    """Register strategies that estimate fingers (visible or hidden): ``register(name, factory)``.

    Called once at start-up, and again when a profile is switched;
    ``factory(ctx)`` returns an occlusion strategy (see ``glovedrv.estimation``).

    :param register: callback taking ``(name: str, factory: StrategyFactory)``.
    """


@hookspec
def glovedrv_register_policies(register: Register) -> None:
    """Register combiner policies -- who estimates which finger -- : ``register(name, policy)``.

    Called once at start-up, and again when a profile is switched. The policy is selected by name:
    ``glovedrv run --policy`` / ``glovedrv estimate --policy``, else the hand profile's ``policy`` key,
    else ``best``. ``policy`` is either a :class:`glovedrv.temporal.combiner.CombinerPolicy` (the strategy
    names of each group of fingers, run by the temporal combiner) or a factory ``policy(ctx)``
    returning a whole :class:`~glovedrv.estimation.strategy.Combiner`.

    :param register: callback taking ``(name: str, policy: Policy)``.
    """


# ---------------------------------------------------------------- lifecycle (daemon)
#
# The daemon calls these once per event, one implementation at a time: an
# implementation that raises is logged with its plugin's name and the others
# still run (glovedrv.plugins.call_lifecycle). None of them is firstresult;
# return values are ignored. They run on the daemon's main thread, so keep them
# short: a slow one delays the stream.

@hookspec
def glovedrv_startup(ctx: ComponentContext) -> None:
    """The daemon has opened its source and sinks and is about to process the first frame.

    Called once per ``glovedrv run``, after ``glovedrv_profile_loaded(reason="start")``.

    :param ctx: the active profiles and settings.
    """


@hookspec
def glovedrv_profile_loaded(ctx: ComponentContext, reason: str) -> None:
    """A hand/camera profile pair became active.

    Called at start-up (``reason="start"``), after SIGHUP or a ``reload`` control
    command (``"reload"``) and after a ``switch`` control command (``"switch"``).
    Not called when a reload fails: the old profiles stay active.

    :param ctx: the newly active profiles and settings.
    :param reason: ``"start"``, ``"reload"`` or ``"switch"``.
    """


@hookspec
def glovedrv_shutdown(reason: str) -> None:
    """The daemon has stopped: threads joined, sinks flushed and closed, source closed.

    Called once, last, even when the run ended by an error.

    :param reason: why it stopped: ``"frames"``, ``"duration"``, ``"source ended"``,
        ``"signal SIGTERM"``, ``"control stop"``, ``"error: ..."``.
    """
