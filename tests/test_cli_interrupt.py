"""Ctrl-C in a terminal: SIGINT to the whole process group ends each long command without a traceback.

The signal goes to the group, as a terminal sends it, so the synthetic camera's renderer child
process and the table builder's workers get it too.
"""

from __future__ import annotations

import fcntl
import os
import pty
import re
import signal
import socket
import struct
import subprocess
import sys
import termios

from test_daemon_doubles import UdpCollector


def _start(argv: list[str], tmp_path) -> subprocess.Popen:
    env = {**os.environ, "GLOVEDRV_RUNTIME_DIR": str(tmp_path / "rt"), "GLOVEDRV_HOME": str(tmp_path / "home")}
    return subprocess.Popen([sys.executable, "-m", "glovedrv", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)


def _ctrl_c(proc: subprocess.Popen) -> tuple[int, str, str]:
    os.killpg(proc.pid, signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=120)  # a failure bound only
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        raise AssertionError(f"did not exit after Ctrl-C:\n{err[-1500:]}") from None
    return proc.returncode, out, err


def test_ctrl_c_in_run_with_the_renderer_child(tmp_path):
    with UdpCollector() as col:
        proc = _start(["run", "--source", "synthetic", "--pipeline", "truth", "--stats-interval", "0",
                       "--sink", f"udp://127.0.0.1:{col.port}"], tmp_path)
        try:
            assert col.wait_for(5, timeout_s=120), "the daemon did not stream"
        finally:
            rc, _out, err = _ctrl_c(proc)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert rc == 0 and "stopped (signal SIGINT)" in err


def test_ctrl_c_in_listen_prints_only_the_summary(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = _start(["listen", "--port", str(port)], tmp_path)
    assert proc.stderr is not None
    first = proc.stderr.readline()  # blocks until listen has bound its socket
    assert first.startswith("listening on"), first
    rc, _out, err = _ctrl_c(proc)
    assert "Traceback" not in err, err
    assert rc == 0 and err.strip().splitlines()[-1].startswith("received 0")


def _read_pty(fd: int, until: str | None = None) -> bytes:
    """Read the terminal's output until regex ``until`` matches (or, with None, until the other side closes)."""
    got = b""
    while until is None or not re.search(until.encode(), got):
        try:
            chunk = os.read(fd, 4096)
        except OSError:  # EIO: the process closed the terminal
            break
        if not chunk:
            break
        got += chunk
    return got


def test_ctrl_c_in_tables_build_with_workers(tmp_path):
    master, slave = pty.openpty()  # a terminal for stderr, so the progress bar shows (and tells us it runs)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # tqdm draws nothing at 0 columns
    env = {**os.environ, "GLOVEDRV_HOME": str(tmp_path / "home")}
    proc = subprocess.Popen([sys.executable, "-m", "glovedrv", "tables", "build", "--out", str(tmp_path / "t"),
                             "--workers", "2", "--poses", "20000"], stdout=subprocess.DEVNULL, stderr=slave,
                            env=env, start_new_session=True)
    os.close(slave)
    try:
        seen = _read_pty(master, r"\| *[1-9][0-9]*/20000")  # poses done: the workers are rendering
        os.killpg(proc.pid, signal.SIGINT)
        err = (seen + _read_pty(master)).decode(errors="replace")
        rc = proc.wait(timeout=120)
    finally:
        os.close(master)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert "Traceback" not in err, err[-2000:]
    assert rc == 130 and err.rstrip().endswith("glovedrv tables: interrupted"), err[-500:]
