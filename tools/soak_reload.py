"""Reload soak: N reloads of a running `glovedrv run`, its RSS and thread count after each, then SIGTERM.

The daemon runs as a subprocess (real estimator, synthetic source, one loopback UDP sink this script
reads) on a copy of the built-in right-hand profile. Each reload goes through the control socket
(the same path as SIGHUP); its answer and then fresh datagrams are waited for, so nothing here guesses
timings. ``--edit`` changes the profile's geometry before every reload (a new posture model each time:
the build of the previous one must be cancelled and its model freed); without it the profile is
unchanged (the reload must cost nothing). At the end SIGTERM is sent and the time to exit measured.

    python tools/soak_reload.py --reloads 100           # unchanged profile
    python tools/soak_reload.py --reloads 100 --edit    # new geometry every reload
    python tools/soak_reload.py --reloads 10 --json     # one JSON object (tests/test_reliability_lifecycle.py)

Prints RSS (MiB) and threads after the first reload and after the last (and their ranges), the exit
time ("stopped" in the daemon's log: every thread joined, sinks flushed, source closed; then the process's
exit, which adds the interpreter's teardown) and status. Threads are the daemon's own census (`threads` in
`glovedrv status --json`): the long-lived ones must not grow, and of the one-shot workers (a control request,
a model load, tree builds) no more than two of a kind may be alive at once. Exit status 1 when RSS grew more
than 5 %, threads grew or piled up, or the daemon took over 3 s to stop.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from glovedrv.daemon.control import request
from glovedrv.daemon.stats import ONE_SHOT_THREADS
from glovedrv.profile.io import builtin_profiles_dir


def proc_status(pid: int) -> dict[str, int]:
    """VmRSS (KiB) and Threads of a live process, from /proc."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, val = line.partition(":")
        if key in ("VmRSS", "Threads"):
            out[key] = int(val.split()[0])
    return out


def wait_datagrams(sock: socket.socket, n: int, timeout_s: float) -> bool:
    """True once ``n`` new datagrams arrived (within ``timeout_s``); what was queued before is dropped first."""
    sock.setblocking(False)
    try:
        while True:
            sock.recv(65536)
    except BlockingIOError:
        pass
    end = time.monotonic() + timeout_s
    got = 0
    while got < n:
        left = end - time.monotonic()
        if left <= 0:
            return False
        sock.settimeout(left)
        try:
            sock.recv(65536)
        except TimeoutError:
            return False
        got += 1
    return True


def soak(reloads: int, edit: bool, between: int = 3, timeout_s: float = 120.0) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="glovedrv-soak-reload-"))
    prof = yaml.safe_load((builtin_profiles_dir() / "default_right.yaml").read_text())
    hand = tmp / "hand.yaml"
    hand.write_text(yaml.safe_dump(prof, sort_keys=False))
    rt = tmp / "run"
    env = {**os.environ, "GLOVEDRV_RUNTIME_DIR": str(rt), "GLOVEDRV_HOME": str(tmp / "home")}
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    argv = [sys.executable, "-m", "glovedrv", "run", "--source", "synthetic", "--pipeline", "estimator",
            "--profile", str(hand),
            "--stats-interval", "0", "--instance", "soak", "--sink", f"udp://127.0.0.1:{sock.getsockname()[1]}"]
    log = (tmp / "daemon.log").open("w")
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=log, env=env)
    samples: list[dict[str, int]] = []
    answers: list[dict] = []
    try:
        if not wait_datagrams(sock, 5, timeout_s):
            raise RuntimeError(f"the daemon did not stream (log: {tmp / 'daemon.log'})")
        for i in range(reloads):
            if edit:  # a new geometry every time: 0.01 mm on the index finger's proximal phalanx
                prof["fingers"]["index"]["lengths_mm"]["proximal"] = round(45.81 + 0.01 * (i + 1), 2)
                hand.write_text(yaml.safe_dump(prof, sort_keys=False))
            answers.append(request({"cmd": "reload"}, path=rt / "soak.sock", timeout_s=timeout_s))
            if not wait_datagrams(sock, between, timeout_s):
                raise RuntimeError(f"no datagrams after reload {i + 1}")
            sample = proc_status(proc.pid)
            st = request({"cmd": "status"}, path=rt / "soak.sock", timeout_s=timeout_s)["status"]
            census = st["threads"]
            samples.append({**sample, "long_lived": census["long_lived"], "one_shot": {
                n: census["by_name"].get(n, 0) for n in ONE_SHOT_THREADS},
                "trees_mib": (st.get("posture_trees") or {}).get("mib", 0.0)})
        t0 = time.monotonic()
        sigterm_wall = time.time()
        proc.send_signal(signal.SIGTERM)
        try:
            code = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            code = None
        exit_s = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        sock.close()
        log.close()
    stopped_s = _stopped_after(tmp / "daemon.log", sigterm_wall)
    raw = [s["VmRSS"] / 1024 for s in samples]
    # the posture prior's k-d trees are a cache that fills up to its memory budget while the stream shows new
    # sets of visible tips, reload or not: "flat" is judged on the RSS beside them
    rss = [r - s["trees_mib"] for r, s in zip(raw, samples, strict=True)]
    threads = [s["long_lived"] for s in samples]
    os_threads = [s["Threads"] for s in samples]
    # one-shot workers (a control request, a model load, tree builds) come and go; more than two of a kind at
    # once is a pile-up (two: the status request's connection beside the reload's closing one; a cancelled
    # model load ending beside the new geometry's)
    one_shot_max = {n: max(s["one_shot"][n] for s in samples) for n in ONE_SHOT_THREADS} if samples else {}
    one_shot_ok = all(v <= 2 for v in one_shot_max.values())
    return {
        "reloads": reloads, "edit": edit, "between": between, "ok_answers": sum(1 for a in answers if a.get("ok")),
        "unchanged_answers": sum(1 for a in answers if a.get("unchanged")),
        "rss_mib_first": round(raw[0], 1) if raw else None, "rss_mib_last": round(raw[-1], 1) if raw else None,
        "trees_mib_max": max(s["trees_mib"] for s in samples) if samples else None,
        # RSS beside the trees: single samples still swing by a few MiB (the brute-force columns of sets of
        # fingers not built yet, allocator pages): "flat" compares the medians of the first and the last third
        "rss_mib_first_third": _third_median(rss, first=True), "rss_mib_last_third": _third_median(rss, first=False),
        "raw_rss_mib_first_third": _third_median(raw, first=True),
        "raw_rss_mib_last_third": _third_median(raw, first=False),
        "rss_mib_min": round(min(rss), 1) if rss else None, "rss_mib_max": round(max(rss), 1) if rss else None,
        "threads_first": threads[0] if threads else None, "threads_last": threads[-1] if threads else None,
        "threads_max": max(threads) if threads else None, "one_shot_threads_max": one_shot_max,
        "one_shot_threads_ok": one_shot_ok,
        "os_threads_min": min(os_threads) if os_threads else None,
        "os_threads_max": max(os_threads) if os_threads else None,
        "sigterm_stopped_s": round(stopped_s, 2), "sigterm_exit_s": round(exit_s, 2), "exit_code": code,
        "log": str(tmp / "daemon.log"),
    }


def _third_median(values: list[float], *, first: bool) -> float | None:
    """The median of the first (or the last) third of ``values`` (at least one), rounded; None when empty."""
    if not values:
        return None
    k = max(1, len(values) // 3)
    return round(statistics.median(values[:k] if first else values[-k:]), 1)


def _stopped_after(log_path: Path, sigterm_wall: float) -> float:
    """Seconds from the SIGTERM to the daemon's "stopped (signal SIGTERM)" log line (inf if none)."""
    for line in log_path.read_text().splitlines():
        if "stopped (signal SIGTERM)" in line:
            stamp = datetime.datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f")
            return stamp.timestamp() - sigterm_wall
    return float("inf")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reloads", type=int, default=100)
    ap.add_argument("--edit", action="store_true", help="change the profile's geometry before every reload")
    ap.add_argument("--between", type=int, default=3, metavar="N",
                    help="datagrams to wait for after each reload (default 3; 30 = one second of stream)")
    ap.add_argument("--json", action="store_true", help="print one JSON object only")
    args = ap.parse_args()
    r = soak(args.reloads, args.edit, max(1, args.between))
    rss_growth = (r["rss_mib_last_third"] - r["rss_mib_first_third"]) / r["rss_mib_first_third"]
    ok = abs(rss_growth) <= 0.05 and r["threads_last"] <= r["threads_first"] and r["one_shot_threads_ok"] \
        and r["sigterm_stopped_s"] <= 3.0 \
        and r["exit_code"] == 0 and r["ok_answers"] == r["reloads"]
    if args.json:
        print(json.dumps(r))
    else:
        print(f"{r['reloads']} reloads ({'edited' if r['edit'] else 'unchanged'} profile), "
              f"{r['ok_answers']} answered ok ({r['unchanged_answers']} unchanged)")
        print(f"  RSS MiB beside the posture k-d trees, median of the first -> the last third of the reloads: "
              f"{r['rss_mib_first_third']} -> {r['rss_mib_last_third']} ({rss_growth * 100:+.1f} %; range "
              f"{r['rss_mib_min']}..{r['rss_mib_max']}); with them {r['raw_rss_mib_first_third']} -> "
              f"{r['raw_rss_mib_last_third']} (trees at most {r['trees_mib_max']} MiB)")
        print(f"  long-lived Python threads: {r['threads_first']} -> {r['threads_last']} (max {r['threads_max']}); "
              f"one-shot workers at once, most seen: {r['one_shot_threads_max']}; "
              f"OS threads {r['os_threads_min']}..{r['os_threads_max']}")
        print(f"  SIGTERM -> 'stopped' logged after {r['sigterm_stopped_s']} s, process exit {r['exit_code']} after "
              f"{r['sigterm_exit_s']} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
