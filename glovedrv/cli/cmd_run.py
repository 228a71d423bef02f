"""``glovedrv run``: the daemon (docs/daemon.md)."""

from __future__ import annotations

import argparse
import contextlib
import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, TypeVar

from glovedrv.errors import GlovedrvError, UsageError

log = logging.getLogger("glovedrv.daemon")  # the daemon's logger: INFO is shown by default

DEFAULT_SINK = "udp://127.0.0.1:9301"
DEFAULT_PREVIEW_PORT = 8765  # glovedrv.preview.server.DEFAULT_PORT (not imported: `run` without --preview skips it)
DEFAULT_SOURCE = "camera"

T = TypeVar("T")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "run", help="run the daemon: capture, estimate, stream to sinks",
        description="Capture frames on their own thread, estimate the 20 joint angles, send every estimate "
                    "to each sink. Stops on SIGINT/SIGTERM, --frames or --duration; SIGHUP reloads the profile.",
    )
    add_arguments(p)
    p.add_argument("--preview", nargs="?", const=DEFAULT_PREVIEW_PORT, type=preview_port, metavar="PORT",
                   help=f"also serve the live view at http://127.0.0.1:PORT/ (default port {DEFAULT_PREVIEW_PORT}; "
                        "docs/preview.md)")
    p.set_defaults(func=run)


def add_arguments(p: Any, *, sinks: bool = True) -> None:
    """The options of ``run`` (``glovedrv preview`` takes them all but ``--sink``)."""
    p.add_argument("--profile", action="append", metavar="PROFILE",
                   help="hand profile name or file (default: the current one, else default_right); give it twice, "
                        "a right and a left profile, for two hands in one view (told apart by their marker ids)")
    p.add_argument("--camera", help="camera profile name or file (default: the current one, else webcam_640x480)")
    p.add_argument("--source", default=DEFAULT_SOURCE,
                   help="camera[:INDEX_OR_PATH], video:PATH, images:DIR, synthetic[:MOTION] (default camera: the "
                        "camera profile's device, else index 0; the synthetic demo only when asked; "
                        "synthetic:two_hands shows a right and a left hand)")
    if sinks:
        p.add_argument("--sink", action="append", metavar="URL",
                       help=f"udp://HOST:PORT[?format=json], osc://HOST:PORT, vmc://HOST:PORT, hid:..., "
                            f"opengloves:PATH, console: "
                            f"(repeatable; default {DEFAULT_SINK}; 'none' for no sink)")
    p.add_argument("--frames", type=int, metavar="N", help="stop after N estimates")
    p.add_argument("--duration", type=float, metavar="SECONDS", help="stop after this many seconds")
    p.add_argument("--plugins-dir", metavar="DIR", help="load loose *.py plugins from DIR (or GLOVEDRV_PLUGINS_DIR)")
    p.add_argument("--block-plugin", action="append", default=[], metavar="NAME",
                   help="do not load this plugin (repeatable; adds to GLOVEDRV_BLOCK_PLUGINS)")
    p.add_argument("--stats-interval", type=float, default=5.0, metavar="SECONDS",
                   help="log a statistics line this often (0 = never; default 5)")
    p.add_argument("--no-realtime", action="store_true",
                   help="synthetic source: render as fast as possible instead of at the camera's fps")
    p.add_argument("--no-loop", action="store_true", help="synthetic source: play the motion once, then stop")
    p.add_argument("--render-in-process", action="store_true",
                   help="synthetic source: render in the daemon's own process (default: a child process, "
                        "so rendering does not compete with estimation, as a real camera would not)")
    p.add_argument("--policy", metavar="NAME",
                   help="combiner policy by name: best, thesis, tables, or one a plugin registers (default: the "
                        "hand profile's policy, else best)")
    p.add_argument("--pipeline", choices=("estimator", "truth"), default="estimator",
                   help="'truth' echoes the synthetic ground truth instead of estimating (diagnostics, benchmarks)")
    p.add_argument("--warm-up", type=float, default=30.0, metavar="SECONDS", dest="warm_up",
                   help="before streaming, wait at most this long for the estimator to be ready (posture model, "
                        "k-d trees; 0 = stream at once, the strategies use fallbacks meanwhile)")
    p.add_argument("--sinks-failed-exit", type=float, default=60.0, metavar="SECONDS", dest="sinks_failed_exit",
                   help="when every sink has failed for this long, stop with exit status 1 (0 = never; default 60)")
    p.add_argument("--instance", default="glovedrv", help="control socket name, for several daemons at once")
    p.add_argument("--no-control", action="store_true", help="do not open the control socket")
    p.add_argument("--log-file", metavar="PATH", default=None,
                   help="also append the log to PATH ('none': stderr only; default: the journal when run by the "
                        "service, else $XDG_STATE_HOME/glovedrv/glovedrv.log, rotated)")


def preview_port(text: str) -> int:
    """argparse ``type=``: a port for the live view (a bad one is argparse's one-line usage error, exit 2)."""
    from glovedrv.preview.server import PreviewError, parse_port

    try:
        return parse_port(text)
    except PreviewError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def start_preview(daemon: Any, port: int | None) -> contextlib.ExitStack:
    """The live view's server and worker for ``daemon`` on ``port`` (started now), or nothing when None."""
    if port is None:
        return contextlib.ExitStack()
    from glovedrv.preview import open_preview

    stack, url = open_preview(daemon, port)
    log.info("live view: open %s in a browser", url)
    return stack


def _positive(name: str, v: float | None) -> None:
    if v is not None and v <= 0:
        raise UsageError(f"{name} must be > 0 (got {v})")


def default_profile_names() -> tuple[str, str]:
    """The store's current hand/camera selection, or the built-in defaults."""
    try:
        from glovedrv.profile.store import ProfileStore

        sel = ProfileStore().current()
        return sel.hand, sel.camera
    except (ImportError, AttributeError):
        return "default_right", "webcam_640x480"


def profile_camera_name(profile: str) -> str:
    """``<profile>-camera``: the camera profile ``glovedrv setup`` saves beside hand profile ``profile``."""
    return f"{profile}-camera"


def resolve_profiles(profile: str | None, camera: str | None) -> tuple[str, str]:
    """(hand, camera) names: the given ones; else the current hand, and the camera setup saved for that
    hand (``<hand>-camera`` in the store) when there is one, else the current camera."""
    from glovedrv.profile.store import ProfileStore, looks_like_path

    cur_hand, cur_camera = default_profile_names()
    hand = profile or cur_hand
    if camera:
        return hand, camera
    if not looks_like_path(hand):
        store = ProfileStore()
        own = profile_camera_name(hand)
        try:
            if store.user_path(own, "camera").is_file():
                return hand, own
        except GlovedrvError:  # a hand name too long for the suffix: no camera of its own
            pass
    return hand, cur_camera


def announce_source(spec: str) -> None:
    """The run's first line when its frames are not a real camera's."""
    scheme, _, rest = spec.partition(":")
    if scheme == "synthetic":
        log.warning("source: the SYNTHETIC camera (a rendered hand playing %r), not your webcam; "
                    "`--source camera` (or camera:INDEX) streams a real camera", rest or "demo")


def probe_source(source: Any) -> None:
    """Fail now, in one line, when the source is a camera that is not there (before any model loads)."""
    from glovedrv.capture.camera import CameraSource
    from glovedrv.capture.devices import probe_camera

    if isinstance(source, CameraSource):
        probe_camera(source.device)


def load_profiles(profile: str, camera: str) -> tuple[Any, Any]:
    from glovedrv.profile.io import load_camera_profile, load_hand_profile

    return load_hand_profile(profile), load_camera_profile(camera)


def in_background(fn: Callable[..., T], *args: Any) -> Future[T]:
    """``fn(*args)`` started now on a daemon thread; the Future gives its result (or raises what it raised)."""
    fut: Future[T] = Future()

    def work() -> None:
        try:
            fut.set_result(fn(*args))
        except BaseException as e:  # noqa: BLE001 - handed to whoever waits for the result
            fut.set_exception(e)

    threading.Thread(target=work, name=f"glovedrv-load[{getattr(fn, '__name__', '?')}]", daemon=True).start()
    return fut


def find_tables(hand: Any, explicit: Any) -> Any:
    """The hand's table set (:func:`glovedrv.estimation.tables.find_tables`), or None when it has none."""
    from glovedrv.estimation.tables import find_tables as find

    return find(hand, explicit)


def make_pipeline(kind: str, ctx: Any, registry: Any, tables: Future[Any] | None = None) -> Any:
    """The ``kind`` pipeline for ``ctx``; ``tables``: the hand's table set being loaded (:func:`find_tables`;
    None: the pipeline looks for it)."""
    if kind == "truth":
        from glovedrv.daemon.truth import TruthPipeline

        return TruthPipeline(ctx.hand.hand)
    try:
        from glovedrv.pipeline import build_pipeline
    except ModuleNotFoundError as e:
        if e.name == "glovedrv.pipeline":
            raise UsageError("the estimation pipeline (glovedrv.pipeline) is not part of this checkout; "
                             "use --pipeline truth with the synthetic source") from None
        raise
    if tables is None:
        return build_pipeline(ctx, registry)
    return build_pipeline(ctx, registry, tables=tables.result(), find=False)


def run(args: argparse.Namespace) -> int:
    from glovedrv.logs import daemon_log

    with daemon_log(args.log_file, args.instance) as where:
        return _run(args, where)


def _run(args: argparse.Namespace, log_location: str) -> int:
    _positive("--frames", args.frames)
    _positive("--duration", args.duration)
    if args.stats_interval < 0:
        raise UsageError(f"--stats-interval must be >= 0 (got {args.stats_interval})")
    if not args.sinks_failed_exit >= 0:
        raise UsageError(f"--sinks-failed-exit must be >= 0 seconds (got {args.sinks_failed_exit})")
    if not args.warm_up >= 0:
        raise UsageError(f"--warm-up must be >= 0 seconds (got {args.warm_up})")
    if args.source.partition(":")[0] == "synthetic" and not args.render_in_process:
        from glovedrv.capture.render_spawn import start_render_process

        start_render_process()  # first thing: the stand-in camera's process imports while the daemon loads

    from glovedrv import exiting
    from glovedrv.daemon import Components, Daemon, DaemonConfig, socket_path
    from glovedrv.daemon.control import ensure_not_running
    from glovedrv.daemon.hands import build_sink, check_hands
    from glovedrv.daemon.runner import map_large_allocations
    from glovedrv.hookspecs import ComponentContext
    from glovedrv.plugins import collect, get_plugin_manager
    from glovedrv.profile.io import load_camera_profile, load_hand_profile
    from glovedrv.settings import Settings

    if args.verbose == 0:  # the periodic statistics line is INFO: show it unless asked to be quiet
        logging.getLogger("glovedrv.daemon").setLevel(logging.INFO)
        # and the first-run posture-model build (~25 s during the warm-up), so start-up does not look hung
        logging.getLogger("glovedrv.temporal.posture_model").setLevel(logging.INFO)
    urls = args.sink or [DEFAULT_SINK]
    urls = [u for u in urls if u != "none"]

    announce_source(args.source)
    map_large_allocations()
    control_path = None if args.no_control else socket_path(args.instance)
    if control_path is not None:
        ensure_not_running(control_path)  # before anything slow: a second daemon fails at once
    first, *others = args.profile or [None]
    hand_name, camera_name = resolve_profiles(first, args.camera)
    current: dict[str, Any] = {"profiles": [hand_name, *others], "camera": camera_name}
    settings = Settings(loop=not args.no_loop, realtime=not args.no_realtime,
                        render_process=not args.render_in_process, policy=args.policy)

    def contexts(profiles: list[str], camera: str) -> list[Any]:
        hands = [load_hand_profile(p) for p in profiles]
        check_hands(hands)
        cm = load_camera_profile(camera)
        # a two-hand source (synthetic:two_hands) shows these
        s = settings.with_(hands=tuple(hands)) if len(hands) > 1 else settings
        return [ComponentContext(h, cm, s) for h in hands]

    ctxs = contexts(current["profiles"], current["camera"])
    # the table sets load (mostly decompressing, which runs beside other threads) while the plugins import
    tables = [in_background(find_tables, c.hand, c.settings.tables) for c in ctxs] \
        if args.pipeline == "estimator" else None
    pm = get_plugin_manager(plugins_dir=args.plugins_dir, blocked=args.block_plugin)
    registry = collect(pm)
    current["ctxs"] = ctxs
    ctx = ctxs[0]
    cam = ctx.camera
    source = registry.source(args.source, ctx)
    sinks = [build_sink(u, ctxs, registry.sink) for u in urls]
    probe_source(source)
    prestart = getattr(source, "prestart", None)
    if callable(prestart):  # a render process starts while the pipeline is built and warmed up
        prestart()
    pipelines = [make_pipeline(args.pipeline, c, registry, tables[i] if tables else None)
                 for i, c in enumerate(ctxs)]

    def reloader(profile: str | None, camera: str | None) -> Components:
        ps, c = list(current["profiles"]), camera or current["camera"]
        if profile:  # a switch replaces the profile of the same side (with one hand: the profile)
            side = load_hand_profile(profile).hand
            i = next((k for k, n in enumerate(ps) if load_hand_profile(n).hand == side), 0) if len(ps) > 1 else 0
            ps[i] = profile
        new_ctxs = contexts(ps, c)
        old_ctxs = current["ctxs"]
        if [x.hand for x in new_ctxs] == [x.hand for x in old_ctxs] and new_ctxs[0].camera == old_ctxs[0].camera:
            current.update(profiles=ps, camera=c)  # nothing changed: keep all (the daemon says so)
            return Components(daemon.ctx or old_ctxs[0], daemon.pipeline, others=tuple(daemon.pipelines[1:]))
        new_pipelines = [make_pipeline(args.pipeline, x, registry) for x in new_ctxs]
        new_source = registry.source(args.source, new_ctxs[0]) if camera else None
        current.update(profiles=ps, camera=c, ctxs=new_ctxs)
        return Components(new_ctxs[0], new_pipelines[0], new_source, others=tuple(new_pipelines[1:]))

    config = DaemonConfig(frames=args.frames, duration_s=args.duration, stats_interval_s=args.stats_interval,
                          control_path=control_path,
                          warm_up_s=args.warm_up, log_location=log_location, sinks_failed_exit_s=args.sinks_failed_exit)
    daemon = Daemon(source, pipelines, sinks, ctx=ctx, config=config, pm=pm, reloader=reloader)
    # the console script ends the process once the daemon has stopped and everything is closed, without
    # freeing its heap (models, trees, tables) object by object: seconds on a loaded machine
    exiting.end_without_teardown_after_this_command()
    exiting.keep_until_exit(daemon, current, registry, pipelines)  # (the first pipelines, replaced at a reload)
    preview = start_preview(daemon, getattr(args, "preview", None))  # an ExitStack, empty without --preview
    with preview, daemon.signal_handlers(), daemon:  # handlers first: a signal during start-up or shutdown is handled
        log.info("running: source %s, sinks %s, profile %s, camera %s; log: %s", args.source,
                 ", ".join(urls) or "none", " + ".join(c.hand.name for c in ctxs), cam.name, log_location)
        reason = daemon.run()
    dlog = logging.getLogger("glovedrv.daemon")
    dlog.info("%s", daemon.stats_line())
    never = [w for w in daemon.workers if w.never_opened()]
    for w in never:
        dlog.error("sink %s never opened (%d attempts; last: %s)", w.name, w.failures, w.last_error)
    return 1 if reason in ("source failed", "sinks failed") or never else 0
