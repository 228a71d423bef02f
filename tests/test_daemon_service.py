"""`glovedrv service`: the systemd --user unit is written/removed under XDG_CONFIG_HOME; systemctl never runs."""

from __future__ import annotations

import shlex

import pytest

from glovedrv.cli.cmd_service import systemd_quote
from glovedrv.cli.main import main


@pytest.fixture
def xdg(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    monkeypatch.setattr("glovedrv.cli.cmd_service._systemctl", lambda: None)  # never the real systemctl
    return tmp_path / "cfg" / "systemd" / "user"


def test_install_writes_the_unit_and_prints_what_to_run(xdg, capsys):
    assert main(["service", "install", "--profile", "me", "--source", "camera:0",
                 "--sink", "udp://127.0.0.1:9301", "--sink", "osc://127.0.0.1:9000"]) == 0
    unit = (xdg / "glovedrv.service").read_text()
    out = capsys.readouterr().out
    assert "systemctl --user daemon-reload && systemctl --user enable --now glovedrv.service" in out
    assert "[Service]" in unit and "WantedBy=default.target" in unit and "Restart=on-failure" in unit
    exec_line = next(ln for ln in unit.splitlines() if ln.startswith("ExecStart="))
    argv = shlex.split(exec_line.removeprefix("ExecStart="))
    assert argv[1:4] == ["-m", "glovedrv", "run"]
    assert argv[argv.index("--profile") + 1] == "me" and argv.count("--sink") == 2
    assert main(["service", "install"]) == 2  # exists: needs --force
    assert main(["service", "install", "--force", "--log-file", "/tmp/gd.log"]) == 0
    assert "StandardError=append:/tmp/gd.log" in (xdg / "glovedrv.service").read_text()


def test_status_and_uninstall(xdg, capsys):
    assert main(["service", "status"]) == 1
    assert "not installed" in capsys.readouterr().out
    main(["service", "install", "--instance", "left"])
    assert (xdg / "glovedrv-left.service").exists()
    assert "--instance left" in (xdg / "glovedrv-left.service").read_text()
    assert main(["service", "status", "--instance", "left"]) == 0
    assert "installed" in capsys.readouterr().out
    assert main(["service", "uninstall", "--instance", "left"]) == 0
    assert not (xdg / "glovedrv-left.service").exists()


def test_print_writes_nothing(xdg, capsys):
    assert main(["service", "install", "--print"]) == 0
    assert capsys.readouterr().out.startswith("# Written by")
    assert not xdg.exists()


@pytest.mark.parametrize("arg, quoted", [
    ("plain", "plain"), ("has space", '"has space"'), ("100%", '"100%%"'), ("$HOME", '"$$HOME"'),
    ('say "hi"', '"say \\"hi\\""'),
])
def test_systemd_quoting(arg, quoted):
    assert systemd_quote(arg) == quoted
