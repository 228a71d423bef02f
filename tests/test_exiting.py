"""glovedrv.exiting: the process ends without the heap teardown, but nothing that must run at exit is lost."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import atexit, logging, sys, threading
    from glovedrv.exiting import exit_without_teardown

    out = sys.argv[1]
    atexit.register(lambda: open(out, "a").write("atexit ran\\n"))
    logging.basicConfig(filename=out + ".log", level=logging.INFO)
    logging.getLogger("x").info("the last log line")
    go = threading.Event()

    def work():  # a non-daemon thread still finishing its work when the exit begins
        go.wait(30)
        open(out, "a").write("thread finished\\n")

    threading.Thread(target=work).start()
    sys.stdout.write("stdout without a newline")  # still in the buffer
    go.set()
    exit_without_teardown(int(sys.argv[2]))
""")


def test_exit_runs_the_atexit_handlers_joins_threads_flushes_and_keeps_the_status(tmp_path):
    out = tmp_path / "out.txt"
    for status in (0, 1, 3):
        out.unlink(missing_ok=True)
        r = subprocess.run([sys.executable, "-c", SCRIPT, str(out), str(status)], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == status, r.stderr
        assert r.stdout == "stdout without a newline"
        assert sorted(out.read_text().splitlines()) == ["atexit ran", "thread finished"]
        assert "the last log line" in (tmp_path / "out.txt.log").read_text()


def test_only_the_console_script_ends_this_way(tmp_path, monkeypatch):
    """main() called as a function returns (the in-process tests and embedders rely on it); the console
    entry point ends the process for the commands that ask for it, with their status."""
    from glovedrv import exiting
    from glovedrv.cli import main as cli

    monkeypatch.setenv("GLOVEDRV_RUNTIME_DIR", str(tmp_path / "rt"))
    monkeypatch.setenv("GLOVEDRV_HOME", str(tmp_path / "home"))
    assert cli.main(["run", "--pipeline", "truth", "--warm-up", "-1"]) == 2  # returned, not exited
    assert cli.main(["run", "--source", "synthetic", "--pipeline", "truth", "--frames", "3", "--stats-interval", "0",
                     "--sink", "none", "--no-control"]) == 0
    assert not exiting.ending_without_teardown() and exiting._kept == []  # in-process: the daemon is freed
    r = subprocess.run([sys.executable, "-m", "glovedrv", "run", "--pipeline", "truth", "--warm-up", "-1"],
                       capture_output=True, text=True, timeout=120,
                       env={**os.environ, "GLOVEDRV_RUNTIME_DIR": str(tmp_path / "rt2")})
    assert r.returncode == 2 and "--warm-up" in r.stderr and r.stderr.count("\n") == 1, r.stderr
