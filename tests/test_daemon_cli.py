"""`glovedrv run` command-line errors: one line on stderr, exit status 2."""

from __future__ import annotations

import pytest

from glovedrv.cli.main import main


@pytest.fixture(autouse=True)
def isolated(tmp_path, monkeypatch):
    monkeypatch.setenv("GLOVEDRV_RUNTIME_DIR", str(tmp_path / "rt"))
    monkeypatch.setenv("GLOVEDRV_HOME", str(tmp_path / "home"))


@pytest.mark.parametrize("argv, needle", [
    (["--sink", "carrier-pigeon://x"], "unknown sink scheme 'carrier-pigeon'"),
    (["--sink", "udp://127.0.0.1:99999"], "udp://127.0.0.1:99999"),
    (["--sink", "osc://127.0.0.1:9000?rate=fast"], "rate='fast' must be a number"),
    (["--source", "telepathy:0"], "unknown source scheme 'telepathy'"),
    (["--frames", "0"], "--frames must be > 0"),
    (["--profile", "no_such_profile_xyz"], "no_such_profile_xyz"),
    (["--plugins-dir", "/nonexistent/plugins"], "plugin directory not found"),
    (["--instance", "../../etc"], "--instance"),
])
def test_bad_run_options_exit_2_with_one_line(argv, needle, capsys):
    assert main(["run", "--pipeline", "truth", "--stats-interval", "0", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("glovedrv run: ") and needle in err[0]
