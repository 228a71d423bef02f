"""Accelerated soak: N frames through a real `glovedrv run` with every sink kind on.

The daemon runs as a subprocess on the synthetic source, unthrottled (``--no-realtime``),
with sinks ``udp`` (binary) + ``udp?format=json`` + ``osc`` (each to a loopback socket this
script reads), ``hid:file:`` to a FIFO this script reads, ``opengloves:pty:`` whose pty this
script reads, and ``console:`` to a file. Every received record is checked (decodes, all
angles finite). The daemon's RSS and open file descriptors are sampled from /proc, and its
control socket's status gives dropped frames, errors and per-sink counters.

    python tools/soak.py --frames 100000 --pipeline truth    # the long run (~10 min here)
    python tools/soak.py --frames 3000 --pipeline estimator  # the real estimator
    python tools/soak.py --frames 2000 --json                 # one JSON object (tests/test_reliability_soak.py)

Prints start (after ``--warmup`` frames) and end RSS / fd count, crashes (non-zero exit or
a traceback), NaN count, dropped frames and datagrams. Exit status 1 when a check fails.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from glovedrv.daemon.control import request
from glovedrv.sinks.hid.report import REPORT_SIZE, decode_report
from glovedrv.sinks.opengloves import decode_alpha
from glovedrv.sinks.protocol import decode


def proc_rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return -1


def proc_fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


class Readers:
    """One thread draining every consumer: 3 UDP sockets, the HID FIFO, the OpenGloves pty."""

    def __init__(self, tmp: Path) -> None:
        self.udp, self.json, self.osc = (self._sock() for _ in range(3))
        self.fifo = tmp / "hid.fifo"
        os.mkfifo(self.fifo)
        self.og_link = tmp / "og"
        self.counts = {"udp": 0, "json": 0, "osc": 0, "hid": 0, "opengloves": 0}
        self.bad = {k: 0 for k in self.counts}
        self.nan = 0
        self.lost_udp = 0
        self.last_counter: int | None = None
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def _sock() -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        return s

    def port(self, s: socket.socket) -> int:
        return s.getsockname()[1]

    def start(self) -> None:
        self._t.start()

    def stop(self) -> None:
        self._stop.set()
        self._t.join(3)

    def _udp(self, data: bytes) -> None:
        try:
            p = decode(data)
        except ValueError:
            self.bad["udp"] += 1
            return
        self.counts["udp"] += 1
        if not np.all(np.isfinite(p.angles_deg)):
            self.nan += 1
        if self.last_counter is not None:
            self.lost_udp += max(0, (p.counter - self.last_counter - 1) % (1 << 32))
        self.last_counter = p.counter

    def _json(self, data: bytes) -> None:
        try:
            d = json.loads(data)
            vals = [v for f in d["angles_deg"].values() for v in f.values()]
        except (ValueError, KeyError, AttributeError):
            self.bad["json"] += 1
            return
        self.counts["json"] += 1
        if not all(isinstance(v, (int, float)) and np.isfinite(v) for v in vals):
            self.nan += 1

    def _run(self) -> None:
        fifo_fd = os.open(self.fifo, os.O_RDONLY | os.O_NONBLOCK)
        og_fd = None
        hid_buf = og_buf = b""
        try:
            while not self._stop.is_set():
                if og_fd is None and self.og_link.exists():
                    og_fd = os.open(self.og_link, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
                fds = [self.udp, self.json, self.osc, fifo_fd] + ([og_fd] if og_fd is not None else [])
                ready, _, _ = select.select(fds, [], [], 0.1)
                for r in ready:
                    if r is self.udp or r is self.json or r is self.osc:
                        while True:
                            try:
                                data = r.recv(65536)
                            except BlockingIOError:
                                break
                            if r is self.udp:
                                self._udp(data)
                            elif r is self.json:
                                self._json(data)
                            else:
                                self.counts["osc"] += 1
                                self.bad["osc"] += not data.startswith(b"#bundle")
                    elif r == fifo_fd:
                        try:
                            hid_buf += os.read(fifo_fd, 1 << 16)
                        except BlockingIOError:
                            continue
                        while len(hid_buf) >= REPORT_SIZE:
                            rep, hid_buf = hid_buf[:REPORT_SIZE], hid_buf[REPORT_SIZE:]
                            try:
                                r_ = decode_report(rep)
                                self.counts["hid"] += 1
                                self.nan += not np.all(np.isfinite(r_.angles_deg))
                            except ValueError:
                                self.bad["hid"] += 1
                    elif r == og_fd:
                        try:
                            og_buf += os.read(og_fd, 1 << 16)
                        except (BlockingIOError, OSError):
                            continue
                        *lines, og_buf = og_buf.split(b"\n")
                        for ln in lines:
                            if not ln.strip():
                                continue
                            try:
                                out = decode_alpha(ln.decode("ascii", "replace"))
                                ok = all(c is not None and 0 <= c <= 1 for c in out["curl"])
                            except ValueError:
                                ok = False
                            self.counts["opengloves"] += ok
                            self.bad["opengloves"] += not ok
        finally:
            os.close(fifo_fd)
            if og_fd is not None:
                os.close(og_fd)


def soak(frames: int, pipeline: str = "truth", warmup: int = 1000, motion: str = "demo",
         sample_s: float = 0.5, quiet: bool = False) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="glovedrv-soak-"))
    rd = Readers(tmp)
    rd.start()
    rt = tmp / "rt"
    env = {**os.environ, "GLOVEDRV_RUNTIME_DIR": str(rt), "GLOVEDRV_HOME": str(tmp / "home")}
    sinks = [f"udp://127.0.0.1:{rd.port(rd.udp)}", f"udp://127.0.0.1:{rd.port(rd.json)}?format=json",
             f"osc://127.0.0.1:{rd.port(rd.osc)}?rate=0", f"hid:file:{rd.fifo}",
             f"opengloves:pty:{rd.og_link}?rate=0", f"console:{tmp / 'console.txt'}"]
    argv = [sys.executable, "-m", "glovedrv", "run", "--source", f"synthetic:{motion}", "--no-realtime",
            "--pipeline", pipeline, "--frames", str(frames), "--stats-interval", "0", "--instance", "soak"]
    for s in sinks:
        argv += ["--sink", s]
    t0 = time.monotonic()
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    err_lines: list[str] = []
    err_t = threading.Thread(target=lambda: err_lines.extend(proc.stderr), daemon=True)
    err_t.start()
    samples: list[tuple[float, int, int, int]] = []  # (t, estimates, rss KiB, fds)
    status: dict = {}
    sock = rt / "soak.sock"
    next_print = time.monotonic() + 10
    while proc.poll() is None:
        time.sleep(sample_s)
        try:
            st = request({"cmd": "status"}, path=sock, timeout_s=2.0)["status"]
            rss, fds = proc_rss_kib(proc.pid), proc_fds(proc.pid)
        except Exception:  # noqa: BLE001 - not up yet, or just exited
            continue
        status = st
        samples.append((time.monotonic() - t0, st["pipeline"]["estimates"], rss, fds))
        if not quiet and time.monotonic() >= next_print:
            next_print += 10
            print(f"  {samples[-1][1]:7d} frames  RSS {rss / 1024:6.1f} MiB  fds {fds}  "
                  f"{st['pipeline']['fps']:.0f} fps", file=sys.stderr, flush=True)
    rc = proc.wait()
    wall = time.monotonic() - t0
    err_t.join(2)
    time.sleep(0.3)  # the last datagrams
    rd.stop()
    err = "".join(err_lines)
    after = [s for s in samples if s[1] >= min(warmup, frames // 4)]
    start = after[0] if after else (samples[0] if samples else (0, 0, -1, -1))
    end = samples[-1] if samples else (0, 0, -1, -1)
    src = status.get("source", {})
    out = {
        "frames": frames, "pipeline": pipeline, "exit_code": rc, "wall_s": round(wall, 1),
        "fps": round(frames / wall, 1) if wall else 0.0,
        "crashes": int(rc != 0) + err.count("Traceback"),
        "nan": rd.nan, "received": rd.counts, "bad_records": rd.bad, "udp_datagrams_lost": rd.lost_udp,
        "dropped_frames": src.get("dropped"), "source_errors": src.get("errors"),
        "pipeline_errors": status.get("pipeline", {}).get("errors"),
        "sinks": {s["name"]: {k: s[k] for k in ("state", "sent", "dropped", "skipped", "failures")}
                  for s in status.get("sinks", [])},
        "rss_mib": {"first": round(samples[0][2] / 1024, 1) if samples else None,
                    "start": round(start[2] / 1024, 1), "end": round(end[2] / 1024, 1),
                    "max": round(max(s[2] for s in samples) / 1024, 1) if samples else None},
        "fds": {"start": start[3], "end": end[3], "max": max(s[3] for s in samples) if samples else None},
        "start_at_frame": start[1], "end_at_frame": end[1],
        "stderr_tail": err[-800:] if rc != 0 or "Traceback" in err else "",
    }
    leftovers = [p.name for p in (rt.glob("*.sock") if rt.exists() else [])] + \
        (["og"] if os.path.lexists(rd.og_link) else [])
    out["leftovers"] = leftovers
    shutil.rmtree(tmp, ignore_errors=True)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--pipeline", choices=("truth", "estimator"), default="truth")
    ap.add_argument("--warmup", type=int, default=1000, help="frames before the 'start' RSS/fd sample")
    ap.add_argument("--motion", default="demo")
    ap.add_argument("--json", action="store_true", help="print one JSON object only")
    a = ap.parse_args()
    signal.signal(signal.SIGINT, signal.default_int_handler)
    r = soak(a.frames, a.pipeline, a.warmup, a.motion, quiet=a.json)
    if a.json:
        print(json.dumps(r))
    else:
        print(f"soak: {r['frames']} frames, pipeline {r['pipeline']}, {r['wall_s']} s ({r['fps']} fps)")
        print(f"  RSS MiB first {r['rss_mib']['first']}, start (frame {r['start_at_frame']}) "
              f"{r['rss_mib']['start']}, end (frame {r['end_at_frame']}) {r['rss_mib']['end']}, "
              f"max {r['rss_mib']['max']}")
        print(f"  fds start {r['fds']['start']}, end {r['fds']['end']}, max {r['fds']['max']}")
        print(f"  crashes {r['crashes']} (exit {r['exit_code']}), NaN {r['nan']}, dropped frames "
              f"{r['dropped_frames']}, UDP datagrams lost {r['udp_datagrams_lost']}, pipeline errors "
              f"{r['pipeline_errors']}, source errors {r['source_errors']}")
        print(f"  received {r['received']}, bad {r['bad_records']}")
        for name, s in r["sinks"].items():
            print(f"  sink {name}: {s}")
        if r["leftovers"] or r["stderr_tail"]:
            print(f"  leftovers {r['leftovers']}\n{r['stderr_tail']}")
    ok = r["crashes"] == 0 and r["nan"] == 0 and not r["leftovers"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
