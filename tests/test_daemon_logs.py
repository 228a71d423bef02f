"""Where the daemon logs: a rotating file in the state dir, the journal under systemd; `status` says which."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest
from cli_helpers import quick_run_argv
from test_daemon_doubles import UdpCollector

from glovedrv import logs
from glovedrv.cli.main import main

QUICK_RUN = quick_run_argv()


def test_default_location_follows_the_xdg_state_dir(tmp_path):
    home = str(Path.home())
    assert logs.default_log_file({}) == Path(home) / ".local/state/glovedrv/glovedrv.log"
    assert logs.default_log_file({"XDG_STATE_HOME": "/x/state"}) == Path("/x/state/glovedrv/glovedrv.log")
    assert logs.default_log_file({"GLOVEDRV_HOME": "/g", "XDG_STATE_HOME": "/x"}) == Path("/g/glovedrv.log")


def test_run_appends_its_log_to_the_file(_isolated_store, monkeypatch):
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    before = list(logging.getLogger().handlers)
    assert main(QUICK_RUN) == 0
    text = (_isolated_store / "glovedrv.log").read_text()
    assert "running: source synthetic:open_to_fist" in text and "stopped (" in text
    assert logging.getLogger().handlers == before  # the file handler is gone again


def test_under_systemd_the_journal_and_no_file(_isolated_store, monkeypatch):
    monkeypatch.setenv("JOURNAL_STREAM", "8:12345")
    assert main(QUICK_RUN) == 0
    assert not (_isolated_store / "glovedrv.log").exists()
    with logs.daemon_log(None) as where:
        assert where.startswith("journald") and "journalctl --user -u glovedrv.service" in where


def test_the_file_rotates(tmp_path, monkeypatch):
    monkeypatch.setattr(logs, "MAX_BYTES", 300)
    path = tmp_path / "d.log"
    lg = logging.getLogger("glovedrv.test_rotation")
    lg.setLevel(logging.INFO)
    with logs.daemon_log(str(path)) as where:
        assert where == str(path)
        for i in range(40):
            lg.info("line %d of the rotation test", i)
    assert path.exists() and (tmp_path / "d.log.1").exists() and not (tmp_path / f"d.log.{logs.BACKUPS + 1}").exists()


def test_status_points_at_the_log(tmp_path, _isolated_store, monkeypatch, capsys):
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    with UdpCollector() as col:
        proc = subprocess.Popen([sys.executable, "-m", "glovedrv", "run", "--source", "synthetic", "--pipeline",
                                 "truth", "--stats-interval", "0", "--sink", f"udp://127.0.0.1:{col.port}"],
                                env=dict(os.environ), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            assert col.wait_for(3, timeout_s=120), "the daemon did not stream"
            assert main(["status", "--json"]) == 0
            st = json.loads(capsys.readouterr().out)
            assert st["log"] == str(_isolated_store / "glovedrv.log")
            assert main(["status"]) == 0
            assert f"log      {_isolated_store / 'glovedrv.log'}" in capsys.readouterr().out
        finally:
            main(["status", "--stop"])
            proc.wait(timeout=120)
    assert main(["status"]) == 1
    err = capsys.readouterr().err
    assert str(_isolated_store / "glovedrv.log") in err and "journalctl --user -u glovedrv.service" in err


@pytest.mark.parametrize("choice, want", [("none", "stderr only")])
def test_log_file_none(choice, want):
    with logs.daemon_log(choice) as where:
        assert where.startswith(want)
