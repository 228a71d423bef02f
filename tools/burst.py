"""Burst: `glovedrv run` at its maximum rate for a minute with a `glovedrv listen` consumer attached.

    python tools/burst.py                          # 60 s, --pipeline truth (the daemon + transport)
    python tools/burst.py --pipeline estimator     # the real estimator
    python tools/burst.py --duration 10 --runs 3   # medians over repeated shorter runs

Both are real subprocesses on loopback. Reports per run: frames captured and estimated,
frames dropped by the latest-frame-wins hand-off (capture -> pipeline), estimates dropped
by the UDP sink worker, datagrams sent by the daemon vs received by `listen` (lost), and
listen's latency percentiles; then medians over the runs.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from glovedrv.daemon.control import request

SUMMARY = re.compile(r"received (\d+), lost (\d+) .*?late (\d+), bad (\d+), sender skipped (\d+) frames; "
                     r"(?:latency p50 ([\d.]+) ms, p99 ([\d.]+) ms)?")


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def burst(duration_s: float, pipeline: str) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="glovedrv-burst-"))
    env = {**os.environ, "GLOVEDRV_RUNTIME_DIR": str(tmp / "rt"), "GLOVEDRV_HOME": str(tmp / "home")}
    port = free_port()
    listen = subprocess.Popen([sys.executable, "-m", "glovedrv", "listen", "--port", str(port), "--quiet",
                               "--duration", str(duration_s + 30)], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True)
    time.sleep(1.0)  # the listener is bound before the first datagram
    daemon = subprocess.Popen([sys.executable, "-m", "glovedrv", "run", "--source", "synthetic", "--no-realtime",
                               "--pipeline", pipeline,
                               "--duration", str(duration_s), "--stats-interval", "0", "--instance", "burst",
                               "--sink", f"udp://127.0.0.1:{port}"], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True)
    status: dict = {}
    while daemon.poll() is None:
        time.sleep(0.5)
        try:
            status = request({"cmd": "status"}, path=tmp / "rt" / "burst.sock", timeout_s=2.0)["status"]
        except Exception:  # noqa: BLE001 - not up yet / just exited
            pass
    _out, derr = daemon.communicate()
    time.sleep(0.5)
    listen.send_signal(2)  # SIGINT: listen prints its summary and exits
    _lo, lerr = listen.communicate(timeout=10)
    shutil.rmtree(tmp, ignore_errors=True)
    m = SUMMARY.search(lerr)
    if daemon.returncode != 0 or m is None:
        raise SystemExit(f"burst failed (daemon exit {daemon.returncode}):\n{derr[-1500:]}\n{lerr[-800:]}")
    src, pipe, sink = status["source"], status["pipeline"], status["sinks"][0]
    final = re.search(r"(\d+) sent", derr.strip().splitlines()[-1])
    sent = int(final.group(1)) if final else sink["sent"]
    received = int(m.group(1))
    return {"captured": src["frames"], "estimated": pipe["estimates"], "fps": round(pipe["estimates"] / duration_s, 1),
            "dropped_frames": src["dropped"], "sink_dropped": sink["dropped"], "sent": sent, "received": received,
            "datagrams_lost": max(0, sent - received), "listen_lost": int(m.group(2)),
            "listen_late": int(m.group(3)), "listen_bad": int(m.group(4)),
            "latency_p50_ms": float(m.group(6)) if m.group(6) else None,
            "latency_p99_ms": float(m.group(7)) if m.group(7) else None}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--pipeline", choices=("truth", "estimator"), default="truth")
    a = ap.parse_args()
    results = []
    for i in range(a.runs):
        r = burst(a.duration, a.pipeline)
        results.append(r)
        print(f"run {i + 1}: {r}", flush=True)
    if a.runs > 1:
        med = {k: statistics.median([r[k] for r in results if r[k] is not None] or [0]) for k in results[0]}
        print(f"median of {a.runs}: {med}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
