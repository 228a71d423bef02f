"""SIGTERM -> exit of a real `glovedrv run`, at each phase of its life.

Each run starts `python -m glovedrv run` (synthetic source, one loopback UDP sink this script reads) and
sends SIGTERM at a moment the daemon itself marks, so a slow machine shifts when, never what:

    start-up   at its first log line (profiles and plugins loading; the daemon's handlers are not
               installed yet, so Python's default ends it: exit status -15)
    warm-up    at "warming up the pipeline" (a cached posture model loading)
    build      at "building the posture model" during the warm-up (an empty model cache)
    streaming  once 5 datagrams have arrived
    reload     SIGHUP and at once SIGTERM while streaming (a stop during the reload)
    rebuild    after an edited reload has been answered, at its "building the posture model" line

Measured: seconds from SIGTERM to the daemon's "stopped" line, to the process's exit, and whether a
child process (the renderer, multiprocessing's helpers) outlived it.

    python tools/stop_time.py                              # every phase once
    python tools/stop_time.py --repeat 3 --phases build rebuild
    python tools/stop_time.py --full-teardown              # the same, ending with the interpreter's teardown
    python tools/stop_time.py --json                       # one JSON object per run, a line each

Exit status 1 when a run took 3 s or more to exit, exited with a status other than the phase's, or left
a child process behind.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

from glovedrv.daemon.control import request
from glovedrv.profile.io import builtin_profiles_dir

PHASES = ("start-up", "warm-up", "build", "streaming", "reload", "rebuild")
LIMIT_S = 3.0
BOUND_S = 180.0  # failure bound for each wait on the daemon (a cold start on a loaded machine)
STOPPED = "stopped (signal SIGTERM)"
BUILD = "building the posture model"
# the old way out: main() returns and the interpreter tears its heap down (for side-by-side figures)
FULL_TEARDOWN = "import sys; from glovedrv.cli.main import main; sys.exit(main())"


class Watched:
    """A daemon process, its stderr read on a thread (``seen(text)`` waits for a line), its datagrams
    counted on another."""

    def __init__(self, argv: list[str], env: dict[str, str]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.datagrams = 0
        self.lines: list[tuple[float, str]] = []
        self._cond = threading.Condition()
        self.proc = subprocess.Popen([*argv, "--sink", f"udp://127.0.0.1:{self.port}"], env=env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self._readers = [threading.Thread(target=f, daemon=True) for f in (self._read_log, self._read_udp)]
        for t in self._readers:
            t.start()

    def _read_log(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            with self._cond:
                self.lines.append((time.monotonic(), line))
                self._cond.notify_all()
        with self._cond:
            self.lines.append((time.monotonic(), ""))  # EOF
            self._cond.notify_all()

    def _read_udp(self) -> None:
        while self.proc.poll() is None:
            try:
                self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            with self._cond:
                self.datagrams += 1
                self._cond.notify_all()

    def seen(self, text: str, after: int = 0, timeout_s: float = BOUND_S) -> int:
        """Wait until a line (from index ``after`` on) contains ``text``; its index. RuntimeError at EOF / bound."""
        end = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for i in range(after, len(self.lines)):
                    if text in self.lines[i][1]:
                        return i
                    if self.lines[i][1] == "":
                        raise RuntimeError(f"the daemon ended before logging {text!r}:\n{self.text()[-2000:]}")
                if not self._cond.wait(max(0.0, end - time.monotonic())) and time.monotonic() >= end:
                    raise RuntimeError(f"no {text!r} within {timeout_s:.0f} s:\n{self.text()[-2000:]}")

    def datagrams_more(self, n: int, timeout_s: float = BOUND_S) -> None:
        end = time.monotonic() + timeout_s
        with self._cond:
            goal = self.datagrams + n
            while self.datagrams < goal:
                if self.proc.poll() is not None or time.monotonic() >= end:
                    raise RuntimeError(f"no stream (got {self.datagrams}):\n{self.text()[-2000:]}")
                self._cond.wait(0.5)

    def text(self) -> str:
        return "".join(line for _, line in self.lines)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._readers[0].join(10)
        self.sock.close()


def children_of(pid: int) -> set[int]:
    """The live child processes of ``pid`` (all its threads'), from /proc."""
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            continue
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def stop_at(phase: str, full_teardown: bool = False) -> dict:
    """One daemon, SIGTERM at ``phase``; the figures of that run."""
    with tempfile.TemporaryDirectory(prefix="glovedrv-stop-time-") as tmp:
        return _stop_at(phase, full_teardown, Path(tmp))


def _stop_at(phase: str, full_teardown: bool, tmp: Path) -> dict:
    prof = yaml.safe_load((builtin_profiles_dir() / "default_right.yaml").read_text())
    hand = tmp / "hand.yaml"
    hand.write_text(yaml.safe_dump(prof, sort_keys=False))
    rt = tmp / "run"
    env = {**os.environ, "GLOVEDRV_RUNTIME_DIR": str(rt), "GLOVEDRV_HOME": str(tmp / "home")}
    if phase == "build":  # a geometry with no shipped model and an empty cache: the model is built
        env["XDG_CACHE_HOME"] = str(tmp / "cache")
        prof["fingers"]["index"]["lengths_mm"]["proximal"] = round(45.81 + (os.getpid() % 97 + 1) * 0.011, 3)
        hand.write_text(yaml.safe_dump(prof, sort_keys=False))
    head = [sys.executable, "-c", FULL_TEARDOWN] if full_teardown else [sys.executable, "-m", "glovedrv"]
    argv = [*head, "run", "--source", "synthetic", "--pipeline", "estimator", "--profile", str(hand),
            "--stats-interval", "0", "--instance", "stop"]
    d = Watched(argv, env)
    try:
        if phase == "start-up":
            d.seen("")  # the first line
        elif phase == "warm-up":
            d.seen("warming up the pipeline")
        elif phase == "build":
            d.seen(BUILD)
        else:
            d.datagrams_more(5)
        if phase == "reload":
            d.proc.send_signal(signal.SIGHUP)
        elif phase == "rebuild":
            mark = len(d.lines)
            prof["fingers"]["index"]["lengths_mm"]["proximal"] = round(45.81 + (os.getpid() % 97 + 1) * 0.013, 3)
            hand.write_text(yaml.safe_dump(prof, sort_keys=False))
            answer = request({"cmd": "reload"}, path=rt / "stop.sock", timeout_s=BOUND_S)
            if not answer.get("ok") or answer.get("unchanged"):
                raise RuntimeError(f"reload answered {answer}")
            d.seen(BUILD, after=mark)
        kids = children_of(d.proc.pid)
        t0 = time.monotonic()
        d.proc.send_signal(signal.SIGTERM)
        try:
            code: int | None = d.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            code = None
        exit_s = time.monotonic() - t0
        end = time.monotonic() + 10.0  # multiprocessing's helpers see the pipe close and end by themselves
        while any(_alive(k) for k in kids) and time.monotonic() < end:
            time.sleep(0.05)
        left = sorted(k for k in kids if _alive(k))
    finally:
        d.close()
    stopped = [t for t, line in d.lines if STOPPED in line]
    return {"phase": phase, "full_teardown": full_teardown, "exit_code": code, "exit_s": round(exit_s, 3),
            "stopped_s": round(stopped[0] - t0, 3) if stopped else None, "children": len(kids),
            "children_left": len(left), "datagrams": d.datagrams, "load_1min": round(os.getloadavg()[0], 2)}


def expected_code(phase: str) -> int:
    return -signal.SIGTERM if phase == "start-up" else 0


def run_ok(r: dict) -> bool:
    return r["exit_code"] == expected_code(r["phase"]) and r["exit_s"] < LIMIT_S and r["children_left"] == 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phases", nargs="+", choices=PHASES, default=list(PHASES))
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--full-teardown", action="store_true", help="end with the interpreter's teardown (as before)")
    ap.add_argument("--side-by-side", action="store_true", help="each run twice: as shipped, then --full-teardown")
    ap.add_argument("--json", action="store_true", help="one JSON object per run, a line each")
    args = ap.parse_args()
    modes = (False, True) if args.side_by_side else (args.full_teardown,)
    runs = []
    for _ in range(args.repeat):
        for phase in args.phases:
            for full in modes:
                r = stop_at(phase, full)
                runs.append(r)
                if args.json:
                    print(json.dumps(r), flush=True)
    if not args.json:
        print(f"{'phase':10} {'teardown':8} {'runs':>4} {'stopped s (median)':>18} {'exit s (median, max)':>21} "
              f"{'exit codes':>10} {'children left':>13} {'load':>5}")
        for phase in args.phases:
            for full in modes:
                rs = [r for r in runs if r["phase"] == phase and r["full_teardown"] == full]
                st = [r["stopped_s"] for r in rs if r["stopped_s"] is not None]
                ex = [r["exit_s"] for r in rs]
                print(f"{phase:10} {'full' if full else 'skipped':8} {len(rs):4} "
                      f"{(f'{statistics.median(st):.2f}' if st else '-'):>18} "
                      f"{f'{statistics.median(ex):.2f}, {max(ex):.2f}':>21} "
                      f"{','.join(sorted({str(r['exit_code']) for r in rs})):>10} "
                      f"{sum(r['children_left'] for r in rs):13} {statistics.median(r['load_1min'] for r in rs):5.1f}")
    return 0 if all(run_ok(r) for r in runs if not r["full_teardown"]) else 1


if __name__ == "__main__":
    sys.exit(main())
