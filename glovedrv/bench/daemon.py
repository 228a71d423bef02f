#!/usr/bin/env python3
"""Benchmark the daemon on the synthetic camera (640x480, 30 fps): latency, CPU, max fps.

    python -m glovedrv.bench.daemon [--repeats 3] [--seconds 5] [--pipeline auto|estimator|truth]
    python -m glovedrv.bench.daemon --preview off,idle,client    # the live view's cost (docs/preview.md)

Per repeat:
  * realtime run at the camera fps, one UDP sink to a loopback listener: end-to-end
    latency capture timestamp -> datagram received (p50, p99), the daemon's own
    capture -> sendto() returned, and CPU % of one core (process CPU time / wall
    time). With --render-process (the default, as `glovedrv run`) the renderer runs in
    a child process whose CPU is not counted (a real camera does not render), but the
    capture thread's reading of frames from it is, as a camera driver's would be; with
    --no-render-process the renderer's share (read() on the capture thread) is taken out;
  * unthrottled run (no pacing): estimates per second the daemon sustains.
With ``--preview MODES`` only realtime runs, one per mode in turn within each repeat: ``off`` (no
live view), ``idle`` (its server running, no page open), ``client`` (a page's two streams, the
MJPEG image and the events, read by a separate process as a browser would).
Prints each repeat and the medians over repeats. Targets: latency p50 < 5 ms,
p99 < 10 ms, CPU < 25 % of one core.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import resource
import socket
import statistics
import subprocess
import sys
import threading
import time

import numpy as np

from glovedrv.daemon import Daemon, DaemonConfig
from glovedrv.hookspecs import ComponentContext
from glovedrv.plugins import collect, get_plugin_manager
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.sinks.protocol import decode
from glovedrv.sinks.udp import UdpSink


class CpuMeteredSource:
    """Wraps a source; adds up the CPU time its read() uses on the capture thread (the renderer)."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.cpu_ns = 0

    @property
    def state(self):
        return self.inner.state

    def open(self):
        self.inner.open()

    def read(self, timeout_s=1.0):
        t0 = time.thread_time_ns()
        f = self.inner.read(timeout_s)
        self.cpu_ns += time.thread_time_ns() - t0
        return f

    def close(self):
        self.inner.close()


class SlowSink:
    """A sink that takes ``delay_s`` per send (a hung/slow device), to show it does not delay the others."""

    def __init__(self, delay_s):
        self.name = f"slow({delay_s * 1e3:.0f} ms)"
        self.delay_s = delay_s

    def open(self):
        pass

    def send(self, estimate):
        time.sleep(self.delay_s)

    def close(self):
        pass


class Listener:
    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.lat_ms: list[float] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                data = self.sock.recv(2048)
            except TimeoutError:
                continue
            now = time.monotonic_ns()
            self.lat_ms.append((now - decode(data).timestamp_ns) / 1e6)

    def close(self):
        self._stop.set()
        self._t.join(1)
        self.sock.close()


# a stand-in for the browser, in its own process: reads the MJPEG and event streams as fast as they come
PAGE_CLIENT = r"""
import http.client, sys, threading
port = int(sys.argv[1])
def read(path):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    c.request("GET", path, headers={"Host": "127.0.0.1:%d" % port})
    r = c.getresponse()
    while r.fp.read(65536):
        pass
ts = [threading.Thread(target=read, args=(p,), daemon=True) for p in ("/stream.mjpg", "/events")]
[t.start() for t in ts]
sys.stdin.read()
"""


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def make_pipeline(kind, ctx, registry):
    from glovedrv.cli.cmd_run import make_pipeline as mk

    return mk(kind, ctx, registry)


def one_run(kind: str, ctx_settings: dict, seconds: float, registry, hand, cam, warmup_s: float = 1.0,
            slow_sink_ms: float = 0.0, preview: str = "off") -> dict:
    ctx = ComponentContext(hand, cam, ctx_settings)
    render_process = bool(ctx_settings.get("render_process"))
    source = CpuMeteredSource(registry.source("synthetic:demo", ctx))
    listener = Listener()
    sink = UdpSink(f"udp://127.0.0.1:{listener.port}")
    sinks = [sink] + ([SlowSink(slow_sink_ms / 1e3)] if slow_sink_ms else [])
    d = Daemon(source, make_pipeline(kind, ctx, registry), sinks,
               config=DaemonConfig(duration_s=seconds + warmup_s, stats_interval_s=0))
    live = contextlib.ExitStack()
    page = None
    if preview != "off":
        from glovedrv.preview import open_preview

        live, url = open_preview(d, 0)
        if preview == "client":
            page = subprocess.Popen([sys.executable, "-c", PAGE_CLIENT, url.rsplit(":", 1)[1].strip("/")],
                                    stdin=subprocess.PIPE)
            if not d.observers[0].hub.wait_watched(10):
                raise RuntimeError("the page client did not connect")
    hub = d.observers[0].hub if d.observers else None
    observer_us: list[float] = []
    if d.observers:  # time the live view's observer, the part on the pipeline thread (after the datagram)
        inner = d.observers[0]

        def timed(daemon, item, est):
            t0 = time.perf_counter_ns()
            inner(daemon, item, est)
            observer_us.append((time.perf_counter_ns() - t0) / 1e3)

        d.observers[0] = timed
    with live, d:
        # warm-up, then measure from a clean slate
        t_w = time.monotonic() + warmup_s
        th = threading.Thread(target=d.run)
        th.start()
        while time.monotonic() < t_w:
            time.sleep(0.01)
        listener.lat_ms.clear()
        n0, c0, w0, r0 = d.processed, cpu_s(), time.monotonic(), source.cpu_ns
        lat_win0 = d.workers[0].latency_ms.count
        img0, st0 = (hub.images_encoded, hub.states_built) if hub else (0, 0)
        th.join()
        n1, c1, w1, r1 = d.processed, cpu_s(), time.monotonic(), source.cpu_ns
        img1, st1 = (hub.images_encoded, hub.states_built) if hub else (0, 0)
    if page is not None:
        page.stdin.close()
        page.wait(5)
    listener.close()
    wall = w1 - w0
    lat = np.asarray(listener.lat_ms)
    own = d.workers[0].latency_ms.values()[-(d.workers[0].latency_ms.count - lat_win0):]
    return {
        "fps": (n1 - n0) / wall,
        "lat_p50": float(np.percentile(lat, 50)) if lat.size else float("nan"),
        "lat_p99": float(np.percentile(lat, 99)) if lat.size else float("nan"),
        "send_p50": float(np.percentile(own, 50)) if own.size else float("nan"),
        "pipeline_p50": float(np.percentile(d.pipeline_ms.values(), 50)),
        "cpu_pct": 100 * (c1 - c0) / wall,
        # in a child process the renderer's CPU is not in RUSAGE_SELF: read() is receiving frames, and counts
        "cpu_no_render_pct": 100 * ((c1 - c0) - (0 if render_process else (r1 - r0) / 1e9)) / wall,
        "render_pct": 100 * (r1 - r0) / 1e9 / wall,
        "pipeline_cpu_p50": float(np.percentile(d.pipeline_cpu_ms.values(), 50)),
        "received": int(lat.size),
        "dropped": d.status()["source"]["dropped"],
        "jpeg_fps": (img1 - img0) / wall,
        "preview_cpu_p50": float(np.median(inner.work_cpu_ms.values())) if page is not None else 0.0,
        "observer_us_p50": float(np.median(observer_us)) if observer_us else 0.0,
        "observer_us_p99": float(np.percentile(observer_us, 99)) if observer_us else 0.0,
        "state_fps": (st1 - st0) / wall,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--pipeline", choices=("auto", "estimator", "truth"), default="auto")
    ap.add_argument("--profile", default="default_right")
    ap.add_argument("--render-process", action=argparse.BooleanOptionalAction, default=True,
                    help="render the synthetic camera in a child process, as `glovedrv run` does (default on)")
    ap.add_argument("--camera", default="webcam_640x480")
    ap.add_argument("--slow-sink-ms", type=float, default=0.0,
                    help="add a second sink taking this long per send (isolation check: UDP latency must not change)")
    ap.add_argument("--preview", metavar="MODES",
                    help="comma-separated live-view modes to compare (off, idle, client); realtime runs only")
    args = ap.parse_args()
    kind = args.pipeline
    if kind == "auto":
        kind = "estimator" if importlib.util.find_spec("glovedrv.pipeline") else "truth"
    pm = get_plugin_manager()
    registry = collect(pm)
    hand, cam = load_hand_profile(args.profile), load_camera_profile(args.camera)
    slow = f"; plus a sink taking {args.slow_sink_ms:g} ms per send" if args.slow_sink_ms else ""
    where = ("rendering in a child process (as glovedrv run does; its CPU is the camera's, not counted)"
             if args.render_process else "rendering in the daemon's process")
    print(f"{where}")
    print(f"pipeline: {kind}{slow}; camera {cam.name} {cam.resolution[0]}x{cam.resolution[1]} at {cam.fps:g} fps; "
          f"{args.repeats} x {args.seconds:g} s per mode")
    if args.preview:
        return bench_preview(args, kind, registry, hand, cam)
    rt, fast = [], []
    for i in range(args.repeats):
        r = one_run(kind, {"loop": True, "realtime": True, "render_process": args.render_process}, args.seconds,
                    registry, hand, cam,
                    slow_sink_ms=args.slow_sink_ms)
        rt.append(r)
        print(f"  realtime #{i + 1}: {r['fps']:.1f} fps, latency p50 {r['lat_p50']:.2f} ms p99 {r['lat_p99']:.2f} ms"
              f" (capture->sendto p50 {r['send_p50']:.2f} ms, of which pipeline {r['pipeline_p50']:.2f} ms, "
              f"{r['pipeline_cpu_p50']:.2f} ms CPU), CPU {r['cpu_pct']:.1f} % of one core "
              f"({r['render_pct']:.1f} % {'reading frames' if args.render_process else 'rendering'}, "
              f"{r['cpu_no_render_pct']:.1f} % {'counted' if args.render_process else 'the rest'}), "
              f"{r['received']} received, {r['dropped']} dropped")
        f = one_run(kind, {"loop": True, "realtime": False, "render_process": args.render_process}, args.seconds,
                    registry, hand, cam)
        fast.append(f)
        print(f"  unthrottled #{i + 1}: {f['fps']:.1f} estimates/s ({f['dropped']} frames dropped by "
              f"latest-frame-wins)")
    med = {k: statistics.median(r[k] for r in rt) for k in rt[0]}
    fmax = statistics.median(f["fps"] for f in fast)
    print(f"median realtime: latency p50 {med['lat_p50']:.2f} ms (target < 5), p99 {med['lat_p99']:.2f} ms "
          f"(target < 10); CPU {med['cpu_no_render_pct']:.1f} % of one core without rendering (target < 25; "
          f"{med['render_pct']:.1f} % of it {'reading frames' if args.render_process else 'rendering, not counted'}); "
          f"{med['fps']:.1f} fps; pipeline p50 {med['pipeline_p50']:.2f} ms ({med['pipeline_cpu_p50']:.2f} ms CPU)")
    print(f"median unthrottled: {fmax:.1f} estimates/s")
    return 0


def bench_preview(args, kind, registry, hand, cam) -> int:
    modes = [m.strip() for m in args.preview.split(",") if m.strip()]
    bad = [m for m in modes if m not in ("off", "idle", "client")]
    if bad:
        print(f"--preview: unknown mode(s) {', '.join(bad)} (off, idle, client)", file=sys.stderr)
        return 2
    runs: dict[str, list[dict]] = {m: [] for m in modes}
    settings = {"loop": True, "realtime": True, "render_process": args.render_process}
    for i in range(args.repeats):
        for m in modes:
            r = one_run(kind, settings, args.seconds, registry, hand, cam, preview=m)
            runs[m].append(r)
            print(f"  {m:<6} #{i + 1}: {r['fps']:.1f} fps, latency p50 {r['lat_p50']:.2f} ms "
                  f"p99 {r['lat_p99']:.2f} ms, "
                  f"pipeline p50 {r['pipeline_p50']:.2f} ms, CPU {r['cpu_pct']:.1f} % of one core, "
                  f"{r['jpeg_fps']:.1f} JPEG/s, {r['state_fps']:.1f} states/s, preview thread "
                  f"{r['preview_cpu_p50']:.2f} ms CPU per frame, observer p50 {r['observer_us_p50']:.1f} us "
                  f"p99 {r['observer_us_p99']:.1f} us", flush=True)
    for m, rs in runs.items():
        med = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
        print(f"median {m:<6}: latency p50 {med['lat_p50']:.2f} ms, p99 {med['lat_p99']:.2f} ms; pipeline p50 "
              f"{med['pipeline_p50']:.2f} ms; CPU {med['cpu_pct']:.1f} %; {med['jpeg_fps']:.1f} JPEG/s, "
              f"{med['state_fps']:.1f} states/s; preview thread {med['preview_cpu_p50']:.2f} ms CPU per frame; "
              f"observer on the pipeline thread p50 {med['observer_us_p50']:.1f} us, "
              f"p99 {med['observer_us_p99']:.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
