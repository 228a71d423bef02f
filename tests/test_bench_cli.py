"""``glovedrv bench``: the benchmarks ship in the package and run as modules."""

from __future__ import annotations

import subprocess
import sys

from glovedrv import bench
from glovedrv.cli.main import main


def test_lists_every_shipped_benchmark_with_its_summary(capsys):
    names = bench.available()
    assert {"daemon", "estimation", "fk", "render", "temporal"} <= set(names)
    assert main(["bench"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == names
    assert all(len(line.split()) > 1 for line in lines), "every benchmark says what it measures"


def test_unknown_benchmark_is_a_usage_error(capsys):
    assert main(["bench", "no_such_bench"]) == 2
    err = capsys.readouterr().err
    assert "no_such_bench" in err and "fk" in err


def test_a_benchmark_runs_as_a_module():
    r = subprocess.run([sys.executable, "-m", "glovedrv.bench.fk", "--poses", "500", "--repeats", "1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "FK, 500 poses" in r.stdout
