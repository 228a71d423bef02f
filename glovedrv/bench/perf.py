#!/usr/bin/env python3
"""Performance figures of the daemon and the estimator, optionally side by side with another revision.

    python -m glovedrv.bench.perf                          # this checkout: every figure, medians of 3
    python -m glovedrv.bench.perf --against HEAD~1         # and a temporary worktree of HEAD~1, alternated
    python -m glovedrv.bench.perf --against /other/checkout/.venv/bin/python --figures start,rss
    glovedrv bench perf --against main

Figures (each run in a child process of the interpreter under test, so both sides are measured the same way):

- ``start``: ``glovedrv run --source synthetic:demo`` to its first UDP datagram, caches warm (one untimed run
  first), seconds;
- ``start_inproc``: the same with ``--render-in-process`` (no render process to wait for: the daemon's own
  start-up, as with a camera that opens at once);
- ``fresh``: the same (render process) with a fresh ``HOME`` and XDG folders (a first run on a new machine), seconds;
- ``rss``: the daemon's resident memory (``VmRSS``, MiB) after ``--seconds`` of streaming the demo, and its peak;
- ``daemon``: ``python -m glovedrv.bench.daemon --pipeline estimator --repeats 1`` -- capture -> datagram
  latency p50 / p99 (ms) and CPU % of one core at 30 fps;
- ``estimate``: ``glovedrv estimate --json`` on 120 frames of the ``hidden_motion`` motion (hidden fingers), PNG
  decode included: the time per frame once it runs (between the output lines of frame 20 and the last), ms;
- ``knn``: the posture prior's exact 64-nearest search over the shipped model of ``default_right`` (100 000
  postures), for sets of seen tips with no k-d tree (the brute force: the first frame of a set, and the next
  ones) and with one, ms per query (median over 5 sets x 40 queries near model postures).

``--against REV`` checks REV out into a temporary git worktree and runs it with this interpreter and REV's source
first on ``PYTHONPATH`` (so the same dependencies); ``--against PATH`` takes another checkout's Python instead.
Old and new runs alternate within each repeat, so a machine whose load changes affects both alike; the table
gives the median over ``--repeats`` of each, and new / old.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

FIGURES = ("start", "start_inproc", "fresh", "rss", "daemon", "estimate", "knn")
# (figure key, label, unit, target) in table order
ROWS = (
    ("start_s", "run -> first datagram, caches warm", "s", "<= 1.0"),
    ("start_inproc_s", "  the same, rendering in the daemon", "s", "-"),
    ("fresh_s", "run -> first datagram, fresh HOME", "s", "<= 2.0"),
    ("rss_mib", "daemon RSS while streaming", "MiB", "<= 200"),
    ("hwm_mib", "daemon peak RSS (VmHWM)", "MiB", "-"),
    ("lat_p50", "capture -> datagram p50", "ms", "<= 3"),
    ("lat_p99", "capture -> datagram p99", "ms", "<= 6"),
    ("cpu_pct", "daemon CPU at 30 fps", "% core", "<= 10"),
    ("estimate_ms", "estimate per frame, hidden fingers", "ms", "<= 3"),
    ("knn_first_ms", "k-NN, a set's first frame without tree", "ms", "-"),
    ("knn_brute_ms", "k-NN, its next frames (brute force)", "ms", "-"),
    ("knn_tree_ms", "k-NN with a k-d tree", "ms", "-"),
)
FRAMES, SKIP_FRAMES = 120, 20  # estimate: frames rendered, and the first ones left out (history filling)
TIMEOUT_S = 300.0


@dataclass
class Side:
    """One interpreter under test: its command prefix and environment."""

    name: str
    python: str
    env: dict[str, str] = field(default_factory=dict)

    def cmd(self, *args: str) -> list[str]:
        return [self.python, "-m", "glovedrv.cli.main", *args]

    def environ(self, **extra: str) -> dict[str, str]:
        """The child's environment: bytecode caches are written (as a wheel install has them)."""
        env = {**os.environ, **self.env, **extra}
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        return env


def first_datagram(side: Side, env: dict[str, str], frames: int = 3, *extra: str) -> float:
    """Seconds from starting ``glovedrv run`` (with ``extra`` options) to its first datagram (the run then ends
    after ``frames``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(TIMEOUT_S)
        port = sock.getsockname()[1]
        argv = side.cmd("run", "--source", "synthetic:demo", "--sink", f"udp://127.0.0.1:{port}", "--frames",
                        str(frames), "--no-control", "--log-file", "none", *extra)
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            sock.recv(65536)
            took = time.perf_counter() - t0
        except TimeoutError:
            proc.kill()
            raise RuntimeError(f"{side.name}: no datagram within {TIMEOUT_S:.0f} s: "
                               f"{proc.communicate()[1].decode(errors='replace')[-500:]}") from None
        _finish(proc)
    return took


def _finish(proc: subprocess.Popen[bytes], timeout_s: float = 60.0) -> None:
    try:
        proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()


@contextlib.contextmanager
def fresh_home() -> Iterator[dict[str, str]]:
    """A new HOME with empty XDG folders, as on a machine glovedrv never ran on."""
    root = Path(tempfile.mkdtemp(prefix="glovedrv-fresh-"))
    try:
        env = {"HOME": str(root)}
        for var in ("XDG_CACHE_HOME", "XDG_CONFIG_HOME", "XDG_STATE_HOME", "XDG_DATA_HOME", "XDG_RUNTIME_DIR"):
            d = root / var.lower()
            d.mkdir(mode=0o700)
            env[var] = str(d)
        yield env
    finally:
        shutil.rmtree(root, ignore_errors=True)


def _status_kib(pid: int, key: str) -> int:
    with open(f"/proc/{pid}/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"/proc/{pid}/status has no {key}")


def daemon_rss(side: Side, seconds: float) -> dict[str, float]:
    """VmRSS and VmHWM (MiB) of a ``glovedrv run`` after ``seconds`` of streaming the demo (renderer excluded:
    it runs in a child process, as a camera would not)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(TIMEOUT_S)
        port = sock.getsockname()[1]
        argv = side.cmd("run", "--source", "synthetic:demo", "--sink", f"udp://127.0.0.1:{port}", "--no-control",
                        "--log-file", "none")
        proc = subprocess.Popen(argv, env=side.environ(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            sock.recv(65536)
            end = time.monotonic() + seconds
            sock.settimeout(1.0)
            while time.monotonic() < end:  # keep reading, so the sink never backs up
                with contextlib.suppress(TimeoutError):
                    sock.recv(65536)
            out = {"rss_mib": _status_kib(proc.pid, "VmRSS") / 1024, "hwm_mib": _status_kib(proc.pid, "VmHWM") / 1024}
        finally:
            proc.send_signal(signal.SIGINT)
            _finish(proc)
    return out


DAEMON_LINE = re.compile(r"realtime #1: .*?latency p50 ([\d.]+) ms p99 ([\d.]+) ms.*?CPU ([\d.]+) % of one core")


def daemon_latency(side: Side, seconds: float) -> dict[str, float]:
    """p50 / p99 capture -> datagram (ms) and CPU % of one core, from one realtime run of glovedrv.bench.daemon."""
    out = subprocess.run([side.python, "-m", "glovedrv.bench.daemon", "--pipeline", "estimator", "--repeats", "1",
                          "--seconds", f"{seconds:g}"], env=side.environ(), capture_output=True, text=True,
                         timeout=TIMEOUT_S)
    m = DAEMON_LINE.search(out.stdout)
    if m is None:
        raise RuntimeError(f"{side.name}: glovedrv.bench.daemon printed no realtime line: {out.stderr[-500:]}")
    return {"lat_p50": float(m[1]), "lat_p99": float(m[2]), "cpu_pct": float(m[3])}


def render_frames(root: Path) -> Path:
    """A folder of :data:`FRAMES` frames of ``hidden_motion`` (rendered once, by this checkout, for both sides)."""
    out = root / "frames"
    subprocess.run([sys.executable, "-m", "glovedrv.cli.main", "render", "--motion", "hidden_motion", "--out",
                    str(out), "--frames", str(FRAMES), "--no-mask", "--noise", "2"], check=True,
                   stdout=subprocess.DEVNULL)
    if len(list(out.glob("*.png"))) < FRAMES:
        raise RuntimeError(f"rendered fewer than {FRAMES} frames into {out}")
    return out


def estimate_marginal(side: Side, frames: Path) -> dict[str, float]:
    """Time per frame of ``glovedrv estimate --json`` once it runs (start-up and model load left out): the time
    between the output lines of frames :data:`SKIP_FRAMES` and the last, over the frames between."""
    argv = side.cmd("estimate", str(frames), "--json")
    proc = subprocess.Popen(argv, env=side.environ(PYTHONUNBUFFERED="1"), stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL)
    assert proc.stdout is not None
    stamps = [time.perf_counter() for _ in iter(proc.stdout.readline, b"")]
    if proc.wait(TIMEOUT_S) != 0 or len(stamps) != FRAMES:
        raise RuntimeError(f"{side.name}: glovedrv estimate exited {proc.returncode} after {len(stamps)} frames")
    return {"estimate_ms": 1e3 * (stamps[-1] - stamps[SKIP_FRAMES]) / (FRAMES - 1 - SKIP_FRAMES)}


# run by the interpreter under test: only names both sides have (PostureStrategy._columns_for, BruteKnn, _build)
KNN_CHILD = r"""
import json, statistics, time
import numpy as np
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.temporal.posture import PostureStrategy
from glovedrv.temporal.posture_model import posture_model_for
from glovedrv.temporal import posture_trees as pt
hand, cam = load_hand_profile("default_right"), load_camera_profile("webcam_640x480")
strat = PostureStrategy(hand, posture_model_for(hand, cam))
store = getattr(strat, "_store", None)
if store is not None:
    store.ready()  # as a live stream's warm-up makes it
rng = np.random.default_rng(0)
first, brute, tree = [], [], []
for key in [(0, 1), (0, 3, 4), (2,), (), (0, 1, 2, 3)]:
    cols = strat._columns_for(key)
    dense = cols.dense()
    qs = [dense[i] + rng.normal(0, 0.3, dense.shape[1]) for i in rng.integers(0, len(dense), 40)]
    kd = pt._build(dense)
    for q in qs:
        t0 = time.process_time()
        b = pt.BruteKnn(cols)
        b.query(q, 64)
        first.append(time.process_time() - t0)
        t0 = time.process_time()
        b.query(q + 1e-3, 64)
        brute.append(time.process_time() - t0)
        t0 = time.process_time()
        kd.query(q, 64)
        tree.append(time.process_time() - t0)
print(json.dumps({"knn_first_ms": 1e3 * statistics.median(first), "knn_brute_ms": 1e3 * statistics.median(brute),
                  "knn_tree_ms": 1e3 * statistics.median(tree)}))
"""


def knn_times(side: Side) -> dict[str, float]:
    """The posture prior's k-NN per query, without and with a k-d tree (figure ``knn``), ms of CPU."""
    out = subprocess.run([side.python, "-c", KNN_CHILD], env=side.environ(), capture_output=True, text=True,
                         timeout=TIMEOUT_S)
    if out.returncode != 0:
        raise RuntimeError(f"{side.name}: the k-NN timing failed: {out.stderr[-500:]}")
    return {k: float(v) for k, v in json.loads(out.stdout.strip().splitlines()[-1]).items()}


@contextlib.contextmanager
def against(spec: str) -> Iterator[Side]:
    """The side to compare with: another interpreter (a path), or a git revision in a temporary worktree."""
    p = Path(spec)
    if p.is_file() and os.access(p, os.X_OK):
        yield Side(f"old ({spec})", str(p))
        return
    repo = Path(__file__).resolve().parents[2]
    if not (repo / ".git").exists():
        raise SystemExit(f"--against {spec}: not an interpreter, and {repo} is not a git checkout to take a "
                         "revision from")
    tmp = Path(tempfile.mkdtemp(prefix="glovedrv-against-"))
    tree = tmp / "tree"
    try:
        subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", "-q", str(tree), spec], check=True)
        yield Side(f"old ({spec})", sys.executable, {"PYTHONPATH": str(tree)})
    finally:
        subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(tree)], check=False,
                       capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)


def where_from(side: Side) -> str:
    """The glovedrv package the side imports (a check that the comparison compares what it says)."""
    out = subprocess.run([side.python, "-c", "import glovedrv, os; print(os.path.dirname(glovedrv.__file__))"],
                         env=side.environ(), capture_output=True, text=True, check=True)
    return out.stdout.strip()


def measure(fig: str, side: Side, args: argparse.Namespace, frames: Path | None) -> dict[str, float]:
    if fig == "start":
        return {"start_s": first_datagram(side, side.environ())}
    if fig == "start_inproc":
        return {"start_inproc_s": first_datagram(side, side.environ(), 3, "--render-in-process")}
    if fig == "fresh":
        with fresh_home() as env:
            return {"fresh_s": first_datagram(side, side.environ(**env))}
    if fig == "rss":
        return daemon_rss(side, args.seconds)
    if fig == "daemon":
        return daemon_latency(side, args.seconds)
    if fig == "knn":
        return knn_times(side)
    assert frames is not None
    return estimate_marginal(side, frames)


def table(sides: list[Side], results: dict[str, dict[str, list[float]]]) -> str:
    names = [s.name for s in sides]
    head = f"{'figure':<38} {'unit':<7}" + "".join(f" {n[:20]:>20}" for n in names)
    head += (" new/old" if len(sides) == 2 else "") + "   target"
    lines = [head, "-" * len(head)]
    for key, label, unit, target in ROWS:
        if not any(results[n].get(key) for n in names):
            continue
        med = [statistics.median(results[n][key]) if results[n].get(key) else float("nan") for n in names]
        row = f"{label:<38} {unit:<7}" + "".join(f" {m:>20.2f}" for m in med)
        if len(sides) == 2:
            row += f" {med[1] / med[0]:>7.2f}" if med[0] else "       -"
        lines.append(row + f"   {target}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", metavar="REV_OR_PYTHON",
                    help="also measure this git revision (temporary worktree) or another checkout's python")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each figure per side (default 3; medians)")
    ap.add_argument("--figures", default=",".join(FIGURES), help=f"comma-separated subset of {','.join(FIGURES)}")
    ap.add_argument("--seconds", type=float, default=5.0, help="streaming time of the rss and daemon runs")
    args = ap.parse_args(argv)
    figs = [f.strip() for f in args.figures.split(",") if f.strip()]
    bad = [f for f in figs if f not in FIGURES]
    if bad or args.repeats < 1:
        ap.error(f"unknown figure {bad[0]!r} (choose from {', '.join(FIGURES)})" if bad else "--repeats must be >= 1")
    new = Side("new (this checkout)", sys.executable)
    with contextlib.ExitStack() as stack:
        sides = [stack.enter_context(against(args.against)), new] if args.against else [new]
        # children start in an empty directory: a checkout's own folder on sys.path ('-m' puts the working
        # directory first) would otherwise shadow the revision on PYTHONPATH
        stack.enter_context(contextlib.chdir(stack.enter_context(tempfile.TemporaryDirectory(prefix="glovedrv-perf-"))))
        origins = [where_from(s) for s in sides]
        for s, origin in zip(sides, origins, strict=True):
            print(f"{s.name}: {s.python}, glovedrv from {origin}", flush=True)
        if len(set(origins)) < len(origins):
            raise SystemExit(f"--against {args.against}: both sides import glovedrv from {origins[0]}")
        frames = None
        if "estimate" in figs:
            frames = render_frames(Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="glovedrv-perf-"))))
        if "start" in figs or "start_inproc" in figs:  # warm the caches: one untimed run each
            for s in sides:
                first_datagram(s, s.environ())
        results: dict[str, dict[str, list[float]]] = {s.name: {} for s in sides}
        for fig in figs:
            for r in range(args.repeats):
                order = sides if r % 2 == 0 else sides[::-1]  # alternate who goes first
                for s in order:
                    got = measure(fig, s, args, frames)
                    for k, v in got.items():
                        results[s.name].setdefault(k, []).append(v)
                    vals = ", ".join(f"{k} {v:.2f}" for k, v in got.items())
                    print(f"  {fig} #{r + 1} {s.name}: {vals}", flush=True)
        print()
        print(table(sides, results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
