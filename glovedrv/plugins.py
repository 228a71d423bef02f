"""The plugin manager: built-ins, entry points and a plugin directory, one path for all.

Modelled on pluggy's eggsample host and datasette (docs/plugins.md):

- :func:`get_plugin_manager` adds the hook specs, registers every module of
  :data:`DEFAULT_PLUGINS` (built-in plugins are plugins like any other), then the
  setuptools entry points of group ``glovedrv``, then loose ``*.py`` files from a
  plugin directory (``--plugins-dir`` / ``GLOVEDRV_PLUGINS_DIR``). A plugin is
  blocked by name (``GLOVEDRV_BLOCK_PLUGINS=a,b`` or ``blocked=``).
- Loading is isolated: a plugin that fails to import, whose hooks do not match
  the specs, or that implements an unknown ``glovedrv_*`` hook is logged with its
  name, recorded in :attr:`GlovedrvPluginManager.failures` and skipped; the rest
  load. ``strict=True`` raises :class:`PluginError` instead (tests, ``plugins --strict``).
- :func:`collect` calls the four register hooks *one implementation at a time*
  (so a raising plugin is isolated and every component is attributed to the
  plugin that registered it) and returns a :class:`Registry` of factories.
  Duplicate names: the later registration wins with a warning. Order: built-ins,
  then entry points, then the plugin directory; within that, ``trylast``
  implementations run first (fallbacks) and ``tryfirst`` last (they win).
"""

from __future__ import annotations

import enum
import importlib
import importlib.metadata
import importlib.util
import logging
import os
import sys
import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType, ModuleType
from typing import TYPE_CHECKING, Any

import pluggy

from glovedrv import hookspecs
from glovedrv.errors import PluginError, UsageError, short_repr
from glovedrv.sinks import URL_QUOTE_CHARS, sink_arg

if TYPE_CHECKING:
    from glovedrv.hookspecs import ComponentContext
    from glovedrv.interfaces import CaptureSource, Sink

log = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "glovedrv"
ENV_PLUGINS_DIR = "GLOVEDRV_PLUGINS_DIR"
ENV_BLOCK = "GLOVEDRV_BLOCK_PLUGINS"

DEFAULT_PLUGINS: tuple[str, ...] = (  # built-in plugins: each module holds its own @hookimpl
    "glovedrv.capture.synthetic",
    "glovedrv.capture.camera",
    "glovedrv.capture.video",
    "glovedrv.capture.images",
    "glovedrv.features.frontend",
    "glovedrv.sinks.udp",
    "glovedrv.sinks.osc",
    "glovedrv.sinks.vmc",
    "glovedrv.sinks.console",
    "glovedrv.sinks.hid.sink",
    "glovedrv.sinks.opengloves",
    "glovedrv.estimation.strategies",
    "glovedrv.temporal.out_of_view",
    "glovedrv.temporal.outline",
    "glovedrv.temporal.strategies",
    "glovedrv.temporal.posture",
    "glovedrv.temporal.thumb_prior",
    "glovedrv.temporal.combiner",
)

DIR_MODULE_PREFIX = "glovedrv_plugins_dir."  # sys.modules name of a loose plugin file


class Kind(enum.Enum):
    """The component kinds, with the register hook that collects each."""

    SOURCE = "glovedrv_register_sources"
    SINK = "glovedrv_register_sinks"
    EXTRACTOR = "glovedrv_register_feature_extractors"
    STRATEGY = "glovedrv_register_occlusion_strategies"
    POLICY = "glovedrv_register_policies"

    @property
    def label(self) -> str:
        return self.name.lower()


@dataclass(frozen=True)
class PluginOrigin:
    """Where a registered plugin came from (shown by ``glovedrv plugins``)."""

    name: str
    kind: str  # "builtin" | "entrypoint" | "file" | "inline"
    location: str  # module name, "dist==version", or file path
    version: str = ""

    def describe(self) -> str:
        if self.kind == "entrypoint":
            return f"entry point ({self.location})"
        if self.kind == "file":
            return f"file {self.location}"
        return f"{self.kind} {self.location}".strip()


@dataclass(frozen=True)
class PluginFailure:
    """A plugin that did not load, or a hook implementation that raised."""

    name: str
    stage: str  # "import" | "register" | "validate" | a hook name
    error: str


class GlovedrvPluginManager(pluggy.PluginManager):
    """A :class:`pluggy.PluginManager` that also remembers origins and load failures."""

    def __init__(self) -> None:
        super().__init__(hookspecs.PROJECT)
        self.origins: dict[str, PluginOrigin] = {}
        self.failures: list[PluginFailure] = []
        self.strict = False

    def register_plugin(self, plugin: object, origin: PluginOrigin) -> bool:
        """Register and validate one plugin; isolate (or, when strict, raise) any failure."""
        name = origin.name
        if self.blocks(name):
            log.info("plugin %s is blocked; not loaded", name)
            return False
        if self.has_plugin(name):
            log.warning("plugin %s (%s) not loaded: a plugin of that name is already registered (%s)",
                        name, origin.describe(), self.origins.get(name, origin).describe())
            return False
        try:
            self.register(plugin, name=name)
        except Exception as e:  # noqa: BLE001 - a broken third-party plugin must not stop the host
            if self.get_plugin(name) is not None:
                self.unregister(name=name)
            self.record_failure(name, "register", e)
            return False
        for hook in self.get_hookcallers(plugin) or ():
            if hook.has_spec():
                continue
            impls = [i for i in hook.get_hookimpls() if i.plugin is plugin and not i.optionalhook]
            if impls:
                self.unregister(name=name)
                self.record_failure(name, "validate",
                                    PluginError(f"unknown hook {hook.name!r} (a typo? see docs/plugins.md)"))
                return False
        self.origins[name] = origin
        log.debug("plugin %s loaded from %s", name, origin.describe())
        return True

    def blocks(self, name: str) -> bool:
        """Whether ``name`` is on pluggy's block list, in full or by its last dotted part
        (``glovedrv.sinks.udp`` is blocked by ``udp`` too)."""
        return self.is_blocked(name) or self.is_blocked(name.rsplit(".", 1)[-1])

    def record_failure(self, name: str, stage: str, error: BaseException) -> None:
        """Log a plugin that did not load (or raise :class:`PluginError` when strict) and remember it."""
        msg = f"{type(error).__name__}: {error}".splitlines()[0]
        self.failures.append(PluginFailure(name, stage, msg))
        if self.strict:
            raise PluginError(f"plugin {name}: {stage} failed: {msg}") from error
        log.error("plugin %s: %s failed, skipped: %s", name, stage, msg)


def blocked_from_env(environ: Mapping[str, str] | None = None) -> tuple[str, ...]:
    raw = (environ if environ is not None else os.environ).get(ENV_BLOCK, "")
    return tuple(p.strip() for p in raw.split(",") if p.strip())


def get_plugin_manager(
    *,
    plugins_dir: str | os.PathLike[str] | None = None,
    blocked: Iterable[str] = (),
    load_entrypoints: bool = True,
    load_builtins: bool = True,
    strict: bool = False,
    environ: Mapping[str, str] | None = None,
) -> GlovedrvPluginManager:
    """A fresh plugin manager with every hook spec and every available plugin registered.

    :param plugins_dir: directory of loose ``*.py`` plugins (default ``$GLOVEDRV_PLUGINS_DIR``);
        files whose name starts with ``_`` or ``.`` are ignored.
    :param blocked: plugin names not to load, in addition to ``$GLOVEDRV_BLOCK_PLUGINS``.
        A built-in may be named in full (``glovedrv.sinks.udp``) or by its last part (``udp``).
    :param load_entrypoints: load the ``glovedrv`` entry-point group.
    :param load_builtins: register :data:`DEFAULT_PLUGINS` (tests turn this off).
    :param strict: raise :class:`PluginError` on the first load failure instead of skipping the plugin.
    :param environ: environment to read (default ``os.environ``).
    """
    env = os.environ if environ is None else environ
    pm = GlovedrvPluginManager()
    pm.strict = strict
    pm.add_hookspecs(hookspecs)
    for name in (*tuple(blocked), *blocked_from_env(env)):
        pm.set_blocked(name)  # the one block list: pluggy's
    if load_builtins:
        for modname in DEFAULT_PLUGINS:
            if pm.blocks(modname):
                log.info("built-in plugin %s is blocked; not loaded", modname)
                continue
            mod = _import_builtin(pm, modname)
            if mod is not None:
                pm.register_plugin(mod, PluginOrigin(modname, "builtin", modname))
    if load_entrypoints:
        _load_entrypoints(pm)
    pdir = plugins_dir if plugins_dir is not None else env.get(ENV_PLUGINS_DIR) or None
    if pdir:
        _load_dir(pm, Path(pdir))
    pm.check_pending()  # every plugin was validated on registration; this cannot fail, it documents the rule
    return pm


def _import_builtin(pm: GlovedrvPluginManager, modname: str) -> ModuleType | None:
    try:
        return importlib.import_module(modname)
    except ModuleNotFoundError as e:
        if e.name == modname:
            log.debug("built-in plugin %s is not part of this checkout; skipped", modname)
            return None
        pm.record_failure(modname, "import", e)
    except Exception as e:  # noqa: BLE001
        pm.record_failure(modname, "import", e)
    return None


def _load_entrypoints(pm: GlovedrvPluginManager) -> None:
    for ep in sorted(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        if pm.blocks(ep.name):
            log.info("entry-point plugin %s is blocked; not loaded", ep.name)
            continue
        dist = getattr(ep, "dist", None)
        dist_name = dist.name if dist is not None else "?"
        version = dist.version if dist is not None else ""
        try:
            plugin = ep.load()
        except Exception as e:  # noqa: BLE001
            pm.record_failure(ep.name, "import", e)
            continue
        pm.register_plugin(plugin, PluginOrigin(ep.name, "entrypoint", f"{dist_name}=={version}", version))


def _load_dir(pm: GlovedrvPluginManager, pdir: Path) -> None:
    if not pdir.is_dir():
        raise PluginError(f"{pdir}: plugin directory not found (check --plugins-dir / {ENV_PLUGINS_DIR})")
    for path in sorted(pdir.glob("*.py")):
        name = path.stem
        if name.startswith(("_", ".")):
            continue
        if pm.blocks(name):
            log.info("plugin file %s is blocked; not loaded", path)
            continue
        modname = DIR_MODULE_PREFIX + name
        try:
            spec = importlib.util.spec_from_file_location(modname, path)
            if spec is None or spec.loader is None:
                raise ImportError(f"cannot load {path}")
            mod = importlib.util.module_from_spec(spec)
            sys.modules[modname] = mod
            spec.loader.exec_module(mod)
        except Exception as e:  # noqa: BLE001
            sys.modules.pop(modname, None)
            pm.record_failure(name, "import", e)
            continue
        pm.register_plugin(mod, PluginOrigin(name, "file", str(path)))


def register_inline(pm: GlovedrvPluginManager, plugin: object, name: str) -> bool:
    """Register an object (class instance, module) as a plugin; for tests and embedding."""
    return pm.register_plugin(plugin, PluginOrigin(name, "inline", type(plugin).__name__))


# ---------------------------------------------------------------- collecting components

@dataclass(frozen=True)
class Registration:
    kind: Kind
    name: str
    factory: Callable[..., Any]
    plugin: str  # name of the plugin that registered it


@dataclass(frozen=True)
class Registry:
    """Every component factory the plugins registered, by kind and name (read-only maps)."""

    sources: Mapping[str, hookspecs.SourceFactory]
    sinks: Mapping[str, hookspecs.SinkFactory]
    extractors: Mapping[str, hookspecs.ExtractorFactory]
    strategies: Mapping[str, hookspecs.StrategyFactory]
    policies: Mapping[str, hookspecs.Policy] = field(default_factory=dict)
    registrations: tuple[Registration, ...] = ()  # everything registered, in call order (incl. overridden)
    failures: tuple[PluginFailure, ...] = ()
    provided_by: Mapping[tuple[str, str], str] = field(default_factory=dict)  # (kind label, name) -> plugin

    def by_plugin(self) -> dict[str, list[str]]:
        """plugin name -> ``["sink udp", ...]`` of what it registered."""
        out: dict[str, list[str]] = {}
        for r in self.registrations:
            out.setdefault(r.plugin, []).append(f"{r.kind.label} {r.name}")
        return out

    def source(self, spec: str, ctx: ComponentContext) -> CaptureSource:
        """Build (not open) the capture source for ``--source SPEC`` (``scheme[:rest]``)."""
        scheme, _, rest = spec.partition(":")
        factory = self.sources.get(scheme)
        if factory is None:
            known = ", ".join(sorted(self.sources)) or "none (no capture plugin loaded)"
            raise UsageError(f"--source {short_repr(spec, URL_QUOTE_CHARS)}: unknown source scheme "
                             f"{short_repr(scheme)} (available: {known})")
        return factory(rest, ctx)

    def sink(self, url: str, ctx: ComponentContext) -> Sink:
        """Build (not open) the sink for ``--sink URL``; the scheme is the part before ``:``."""
        scheme = url.partition(":")[0]
        factory = self.sinks.get(scheme)
        if factory is None:
            known = ", ".join(sorted(self.sinks)) or "none (no sink plugin loaded)"
            raise UsageError(f"{sink_arg(url)}: unknown sink scheme {short_repr(scheme)} "
                             f"(available: {known})")
        return factory(url, ctx)


def _callers(pm: pluggy.PluginManager, hook_name: str) -> list[tuple[str, Callable[..., Any]]]:
    """``(plugin name, caller of its implementation alone)`` for every implementation of ``hook_name``, in
    pluggy's order reversed ("last wins": trylast first, tryfirst last; each in registration order);
    the callers are pluggy's :meth:`~pluggy.PluginManager.subset_hook_caller`, so one plugin's failure
    is isolated from the others'."""
    caller = getattr(pm.hook, hook_name, None)
    if caller is None:
        return []
    everyone = pm.get_plugins()
    return [(impl.plugin_name, pm.subset_hook_caller(hook_name, [p for p in everyone if p is not impl.plugin]))
            for impl in caller.get_hookimpls() if not (impl.hookwrapper or impl.wrapper)]


def _is_policy(obj: object) -> bool:
    from glovedrv.temporal.combiner import CombinerPolicy

    return isinstance(obj, CombinerPolicy)


def collect(pm: GlovedrvPluginManager | pluggy.PluginManager) -> Registry:
    """Call the register hooks (one per :class:`Kind`) and build the :class:`Registry`.

    A hook implementation that raises is logged with its plugin's name and its
    registrations from that call are discarded; the others still count. A
    registration that is not ``(non-empty str, callable)`` is rejected the same way.
    """
    maps: dict[Kind, dict[str, Any]] = {k: {} for k in Kind}
    provided: dict[tuple[str, str], str] = {}
    regs: list[Registration] = []
    failures: list[PluginFailure] = []
    for kind in Kind:
        for plugin_name, call in _callers(pm, kind.value):
            batch: list[Registration] = []

            def register(name: str, factory: Any, _kind: Kind = kind, _plugin: str = plugin_name,
                         _batch: list[Registration] = batch) -> None:
                if not isinstance(name, str) or not name or ":" in name:
                    raise PluginError(f"{_kind.label} name must be a non-empty string without ':' (got {name!r})")
                if not callable(factory) and not (_kind is Kind.POLICY and _is_policy(factory)):
                    raise PluginError(f"{_kind.label} {name!r}: factory must be callable "
                                      f"(got {type(factory).__name__})")
                _batch.append(Registration(_kind, name, factory, _plugin))

            try:
                call(register=register)
            except Exception as e:  # noqa: BLE001 - isolate the plugin
                failure = PluginFailure(plugin_name, kind.value, f"{type(e).__name__}: {e}".splitlines()[0])
                failures.append(failure)
                log.error("plugin %s: %s raised, its registrations are ignored: %s",
                          plugin_name, kind.value, failure.error)
                continue
            for r in batch:
                prev = provided.get((kind.label, r.name))
                if prev is not None:
                    log.warning("%s %r from plugin %s replaces the one from plugin %s",
                                kind.label, r.name, r.plugin, prev)
                maps[kind][r.name] = r.factory
                provided[(kind.label, r.name)] = r.plugin
                regs.append(r)
    prior = tuple(getattr(pm, "failures", ()))
    return Registry(
        sources=MappingProxyType(maps[Kind.SOURCE]),
        sinks=MappingProxyType(maps[Kind.SINK]),
        extractors=MappingProxyType(maps[Kind.EXTRACTOR]),
        strategies=MappingProxyType(maps[Kind.STRATEGY]),
        policies=MappingProxyType(maps[Kind.POLICY]),
        registrations=tuple(regs),
        failures=prior + tuple(failures),
        provided_by=MappingProxyType(provided),
    )


def call_lifecycle(pm: pluggy.PluginManager | None, hook_name: str, **kwargs: Any) -> list[PluginFailure]:
    """Call a lifecycle hook (``glovedrv_startup`` ...) one implementation at a time.

    An implementation that raises is logged with its plugin's name; the others still
    run. Returns the failures (empty when all went well).
    """
    if pm is None:
        return []
    failures: list[PluginFailure] = []
    for plugin_name, call in reversed(_callers(pm, hook_name)):  # pluggy's own order: tryfirst first
        error = _call_with_timeout(plugin_name, call, kwargs, LIFECYCLE_TIMEOUT_S)
        if error:
            f = PluginFailure(plugin_name, hook_name, error)
            failures.append(f)
            log.error("plugin %s: %s raised (ignored): %s", plugin_name, hook_name, f.error)
    return failures


LIFECYCLE_TIMEOUT_S = 5.0  # a lifecycle hook still running after this is abandoned (it must not hang the daemon)


def _call_with_timeout(plugin_name: str, call: Callable[..., Any], kwargs: Mapping[str, Any],
                       timeout_s: float) -> str:
    """Run one plugin's hook implementation on a daemon thread; '' on success, else the error (or the hang)."""
    out: list[str] = []

    def target() -> None:
        try:
            call(**kwargs)
        except Exception as e:  # noqa: BLE001
            out.append(f"{type(e).__name__}: {e}".splitlines()[0])
        else:
            out.append("")

    t = threading.Thread(target=target, name=f"glovedrv-hook[{plugin_name}]", daemon=True)
    t.start()
    t.join(timeout_s)
    if t.is_alive():
        return f"still running after {timeout_s:.0f} s; abandoned"
    return out[0] if out else ""


def hook_names() -> tuple[str, ...]:
    """Names of every hook spec in :mod:`glovedrv.hookspecs` (for docs and tests)."""
    return tuple(sorted(n for n in dir(hookspecs) if n.startswith("glovedrv_")
                        and callable(getattr(hookspecs, n))))


def plugin_table(pm: GlovedrvPluginManager, registry: Registry | None = None) -> list[dict[str, Any]]:
    """One dict per loaded plugin: name, origin, version, hooks, components (``glovedrv plugins``)."""
    registry = registry if registry is not None else collect(pm)
    comps = registry.by_plugin()
    rows: list[dict[str, Any]] = []
    for name, plugin in pm.list_name_plugin():
        if plugin is None:  # blocked
            continue
        origin = pm.origins.get(name, PluginOrigin(name, "inline", type(plugin).__name__))
        hooks = sorted(h.name for h in (pm.get_hookcallers(plugin) or ()))
        rows.append({"name": name, "origin": origin.kind, "location": origin.location,
                     "version": origin.version, "hooks": hooks, "registers": comps.get(name, [])})
    return rows
