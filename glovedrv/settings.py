"""The run's settings: what every component factory may read (``ComponentContext.settings``).

One frozen :class:`Settings` per run, built by the CLI (``glovedrv run`` / ``glovedrv estimate``
options) or by code; a plain mapping passed to :class:`~glovedrv.hookspecs.ComponentContext` is
converted with :meth:`Settings.from_mapping`. Per-frame state is not kept here: it lives in the
objects that own it (the pipeline's history, the combiner's per-finger memory, the per-frame
:class:`~glovedrv.estimation.strategy.EstimationContext`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any

from glovedrv.errors import UsageError

_EMPTY: Mapping[str, Any] = MappingProxyType({})


@dataclass(frozen=True)
class Settings:
    """Every setting glovedrv's built-in components read, with its default.

    Estimation (:mod:`glovedrv.pipeline`):

    - ``policy``: the combiner policy by name (hook ``glovedrv_register_policies``): ``best``,
      ``thesis``, ``tables`` or a plugin's (``--policy``); None: the hand profile's ``policy``,
      else ``best`` (:func:`glovedrv.pipeline.policy_name`).
    - ``extractor``: the feature extractor by name (hook ``glovedrv_register_feature_extractors``).
    - ``tables``: a table-set directory to use instead of the profile's (``estimate --tables``).
    - ``filter``: the output stage's One Euro filter on / off; None: the profile's
      ``temporal.filter.enabled`` (``estimate --no-filter``).
    - ``cuts``: cut detection: True (default thresholds), False, or a mapping of
      :class:`glovedrv.temporal.cuts.CutSettings` fields.
    - ``independent``: every frame on its own, no history (``estimate --independent``).
    - ``opencv_threads``: OpenCV's worker threads for the process (1: per-frame work is small).
    - ``estimation``: options of the built-in strategies (``ik_solver``: ``analytic`` | ``ccd``;
      ``pip_from_tf``: ``synergy`` | ``thesis``; docs/estimation.md).
    - ``frontend``: options of the default front end (docs/frontend.md), a mapping.
    - ``online_size``: learn the hand's scale against the profile from frames with visible tips and
      estimate as for the profile's hand (:mod:`glovedrv.estimation.handsize`); None: on for every
      policy but ``thesis`` (``estimate --online-size / --no-online-size``).
    - ``posture_model``: a loaded :class:`glovedrv.temporal.posture_model.PostureModel` for the
      ``posture`` strategy (tests, benchmarks); None: the cached one for the profile.

    Capture (:mod:`glovedrv.capture`):

    - ``loop``: video / images / synthetic: start again at the end.
    - ``realtime``: synthetic: pace frames to the camera's fps.
    - ``render_process``: synthetic: render in a child process.
    - ``offset_ns``: synthetic: added to every timestamp.
    - ``hands``: synthetic, a two-hand motion (``two_hands``): the daemon's hand profiles it shows;
      None: the context's hand and the other side's built-in default profile.
    - ``render``: synthetic: :class:`glovedrv.render.options.RenderOptions` or a mapping of its fields.
    - ``capture``: cameras: a mapping of :class:`glovedrv.capture.camera.ReconnectPolicy` fields.

    ``extra``: keys no built-in component reads, for plugins' own settings (and the synthetic
    source's flat render options, e.g. ``noise_sigma``).
    """

    policy: str | None = None
    extractor: str = "default"
    tables: str | None = None
    filter: bool | None = None
    cuts: Any = None
    independent: bool = False
    opencv_threads: int = 1
    estimation: Mapping[str, Any] = field(default_factory=lambda: _EMPTY)
    frontend: Mapping[str, Any] | None = None
    posture_model: Any = None
    online_size: bool | None = None
    loop: bool = False
    realtime: bool = False
    render_process: bool = False
    offset_ns: int = 0
    hands: tuple[Any, ...] | None = None
    render: Any = None
    capture: Mapping[str, Any] = field(default_factory=lambda: _EMPTY)
    extra: Mapping[str, Any] = field(default_factory=lambda: _EMPTY)

    def __post_init__(self) -> None:
        for name in ("independent", "loop", "realtime", "render_process"):
            v = getattr(self, name)
            if not isinstance(v, bool):
                raise UsageError(f"setting {name!r} must be true or false, got {v!r}")
        for name in ("filter", "online_size"):
            v = getattr(self, name)
            if v is not None and not isinstance(v, bool):
                raise UsageError(f"setting {name!r} must be true, false or unset, got {v!r}")
        for name in ("estimation", "capture"):
            if not isinstance(getattr(self, name), Mapping):
                raise UsageError(f"setting {name!r} must be a mapping, got {type(getattr(self, name)).__name__}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> Settings:
        """Settings from a mapping of field names; keys that are not fields go to ``extra``."""
        known = {f.name for f in fields(cls)} - {"extra"}
        extra = {k: v for k, v in values.items() if k not in known}
        if "extra" in values:
            extra.update(values["extra"])
        return cls(**{k: v for k, v in values.items() if k in known}, extra=MappingProxyType(extra))

    def with_(self, **changes: Any) -> Settings:
        """A copy with ``changes`` (field names)."""
        return replace(self, **changes)
