"""Fault suite, signals: SIGTERM / SIGINT during every stage of `glovedrv run`.

What must hold: a clean exit status (0 once the daemon exists; before that Python's own
default, -SIGTERM / 130, with nothing opened yet), no traceback, no control socket file
and no created pty link left behind, and - in process - no glovedrv thread left running.
"""

from __future__ import annotations

import importlib.util
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from test_daemon_doubles import UdpCollector

HAVE_PIPELINE = importlib.util.find_spec("glovedrv.pipeline") is not None


def _start(tmp_path: Path, tag: str, port: int, pipeline: str = "truth", extra=()) -> tuple[subprocess.Popen, Path]:
    rt = tmp_path / f"rt_{tag}"
    env = {**os.environ, "GLOVEDRV_RUNTIME_DIR": str(rt), "GLOVEDRV_HOME": str(tmp_path / "home")}
    argv = [sys.executable, "-m", "glovedrv", "run", "--source", "synthetic", "--pipeline", pipeline,
            "--stats-interval", "0",
            "--sink", f"udp://127.0.0.1:{port}", "--sink", f"opengloves:pty:{tmp_path / f'og_{tag}'}", *extra]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env), rt


def _finish(proc: subprocess.Popen, log: DaemonLog | None = None, timeout: float = 60) -> tuple[int, str]:
    """Wait for the daemon's exit (``timeout`` only bounds a failure); its status and stderr (from ``log``
    when a DaemonLog reads it)."""
    try:
        if log is None:
            _out, err = proc.communicate(timeout=timeout)
        else:
            proc.wait(timeout=timeout)
            err = log.text()
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        err = log.text() if log is not None else proc.communicate()[1]
        raise AssertionError(f"daemon did not exit after the signal:\n{err[-1500:]}") from None
    return proc.returncode, err


def _clean(tmp_path: Path, tag: str, rt: Path, err: str) -> None:
    assert "Traceback" not in err, err[-2000:]
    assert not list(rt.glob("*.sock")) if rt.exists() else True, f"socket left in {rt}"
    assert not (tmp_path / f"og_{tag}").exists() and not (tmp_path / f"og_{tag}").is_symlink(), "pty link left"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_while_streaming_during_a_reload_and_twice(tmp_path, sig):
    runs, logs, cols = {}, {}, {}
    try:
        for stage in ("streaming", "reload", "twice"):
            cols[stage] = UdpCollector().__enter__()
            runs[stage] = _start(tmp_path, f"{stage}{sig}", cols[stage].port)
            logs[stage] = DaemonLog(runs[stage][0], ())
        for stage, col in cols.items():
            assert col.wait_for(5, timeout_s=120), f"daemon {stage} did not start streaming"
        for stage, (proc, _) in runs.items():
            if stage == "reload":
                proc.send_signal(signal.SIGHUP)
                time.sleep(0.01)
            proc.send_signal(sig)
            if stage == "twice" and sig == signal.SIGTERM:  # a second SIGINT aborts at once (documented)
                time.sleep(0.01)
                proc.send_signal(sig)
        for stage, (proc, rt) in runs.items():
            rc, err = _finish(proc, logs[stage])
            assert rc == 0, (stage, err[-1500:])
            assert f"stopped (signal {sig.name})" in err, (stage, err[-1500:])
            _clean(tmp_path, f"{stage}{sig}", rt, err)
    finally:
        for proc, _ in runs.values():  # whatever failed above: no daemon outlives the test
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        for col in cols.values():
            col.__exit__(None, None, None)


class DaemonLog:
    """Reads a daemon's stderr on a thread; ``events[text]`` is set (and ``when[text]``, monotonic, noted) when
    a line first contains ``text``."""

    def __init__(self, proc: subprocess.Popen, marks: tuple[str, ...]) -> None:
        self.lines: list[str] = []
        self.events = {m: threading.Event() for m in marks}
        self.when: dict[str, float] = {}
        self._t = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._t.start()

    def _read(self, proc: subprocess.Popen) -> None:
        for line in proc.stderr:
            self.lines.append(line)
            for m, e in self.events.items():
                if m in line and not e.is_set():
                    self.when[m] = time.monotonic()
                    e.set()

    def text(self) -> str:
        self._t.join(10)
        return "".join(self.lines)


# the moments: at once (still importing: Python's default handler), when the control socket opens (the
# daemon's handlers are installed, nothing streams yet), when it says "running" (sinks and source open)
MOMENTS = ("importing", "control socket", "running:")


def test_signals_at_random_moments_of_start_up(tmp_path):
    """Before the daemon exists Python's default applies (nothing opened yet); after, a clean 0. Each signal
    is sent at a moment the daemon's own log marks, so a slow machine only shifts when, not what."""
    rng = random.Random(3)
    procs: list[subprocess.Popen] = []
    try:
        with UdpCollector() as col:
            runs = []
            for k in range(6):
                sig = (signal.SIGTERM, signal.SIGINT)[k % 2]
                moment = MOMENTS[rng.randrange(3)] if k >= 3 else MOMENTS[k]  # each moment at least once
                proc, rt = _start(tmp_path, f"start{k}", col.port)
                procs.append(proc)
                log = DaemonLog(proc, MOMENTS[1:])
                if moment != "importing":
                    assert log.events[moment].wait(120), f"no {moment!r} line:\n{''.join(log.lines)[-1500:]}"
                proc.send_signal(sig)
                runs.append((k, sig, moment, proc, rt, log))
            codes = []
            for k, sig, moment, proc, rt, log in runs:
                try:
                    rc = proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    raise AssertionError(f"daemon {k} did not exit after {sig.name} at {moment!r}") from None
                err = log.text()
                started = "control socket" in err  # the daemon existed (its handlers were installed before this)
                codes.append((sig.name, moment, rc, started))
                assert started == (moment != "importing"), (k, moment, err[-1500:])
                if started:
                    assert rc == 0, (k, sig, rc, err[-1500:])
                    _clean(tmp_path, f"start{k}", rt, err)
                else:  # still importing: Python's default (numpy may turn Ctrl-C into an ImportError, exit 1)
                    assert rc != 0 and not (rt.exists() and list(rt.glob("*.sock")))
                    assert not (tmp_path / f"og_start{k}").exists()
        print("signal, moment, exit code, daemon started:", codes)
    finally:
        for proc in procs:  # whatever failed above: no daemon outlives the test
            if proc.poll() is None:
                proc.kill()
            proc.wait()


@pytest.mark.skipif(not HAVE_PIPELINE, reason="no estimator in this checkout")
def test_sigterm_with_the_real_estimator(tmp_path):
    with UdpCollector() as col:
        proc, rt = _start(tmp_path, "est", col.port, pipeline="estimator")
        try:
            assert col.wait_for(5, timeout_s=120), "estimator daemon did not stream"
            proc.send_signal(signal.SIGTERM)
            rc, err = _finish(proc)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert rc == 0, err[-1500:]
    _clean(tmp_path, "est", rt, err)


def test_in_process_no_orphan_threads_and_no_leftovers(tmp_path, hand, camera):
    """The whole daemon in this process with every sink kind; SIGTERM to ourselves from a timer."""
    from glovedrv.daemon import Daemon, DaemonConfig
    from glovedrv.daemon.truth import TruthPipeline
    from glovedrv.hookspecs import ComponentContext
    from glovedrv.plugins import collect, get_plugin_manager

    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers need the main thread")
    before = {t.ident for t in threading.enumerate()}
    os.mkfifo(tmp_path / "hid.fifo")
    ctx = ComponentContext(hand, camera, {"loop": True, "realtime": False})
    pm = get_plugin_manager(load_entrypoints=False)
    reg = collect(pm)
    with UdpCollector() as col:
        urls = [f"udp://127.0.0.1:{col.port}", f"udp://127.0.0.1:{col.port}?format=json",
                f"osc://127.0.0.1:{col.port}?rate=0", f"hid:file:{tmp_path / 'hid.fifo'}",
                f"hid:file:{tmp_path / 'hid.bin'}", f"opengloves:pty:{tmp_path / 'og'}",
                f"console:{tmp_path / 'console.txt'}"]
        sock = tmp_path / "rt" / "ctl.sock"
        d = Daemon(reg.source("synthetic:open_to_fist", ctx), TruthPipeline(), [reg.sink(u, ctx) for u in urls],
                   ctx=ctx, pm=pm, config=DaemonConfig(stats_interval_s=0, control_path=sock))
        def sigterm_once_every_sink_sent() -> None:  # the FIFO (index 3) has no reader: it only drops
            end = time.monotonic() + 60
            while not all(w.sent > 0 for i, w in enumerate(d.workers) if i != 3) and time.monotonic() < end:
                time.sleep(0.01)
            os.kill(os.getpid(), signal.SIGTERM)

        killer = threading.Thread(target=sigterm_once_every_sink_sent, daemon=True)
        with d, d.signal_handlers():
            killer.start()
            reason = d.run()
        killer.join(60)
        sent = [w.sent for w in d.workers]
    assert reason == "signal SIGTERM"
    assert all(n > 0 for i, n in enumerate(sent) if i != 3), sent  # the FIFO has no reader: it drops
    assert not sock.exists() and not (tmp_path / "og").exists()
    end = time.monotonic() + 30  # threads end as the daemon joins them; this only bounds a failure
    while time.monotonic() < end:
        left = [t for t in threading.enumerate() if t.ident not in before and t.is_alive()]
        if not left:
            break
        time.sleep(0.05)
    assert not left, f"threads left running: {[t.name for t in left]}"


def test_ctrl_c_while_the_command_line_is_being_built_exits_130_without_a_traceback(monkeypatch, capsys):
    """The console script's first moments: the parser (and every command module) is built inside main's try."""
    from glovedrv.cli import main as cli

    def interrupted(*_commands: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["status"]) == 130
    assert "Traceback" not in capsys.readouterr().err
