"""``glovedrv tables build|show|plot`` and their errors."""

from __future__ import annotations

import cv2
import pytest

from glovedrv.cli.main import main
from glovedrv.estimation import find_tables, load_tables
from glovedrv.estimation.reference import default_reference_path


@pytest.fixture(scope="module")
def built_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("tables") / "set"
    assert main(["tables", "build", "--profile", "default_right", "--out", str(d), "--poses", "1000",
                 "--workers", "1", "--seed", "3", "--no-progress"]) == 0
    return d


def test_build_writes_a_loadable_set(built_dir, capsys, hand):
    ts = load_tables(built_dir, hand, strict=True)
    assert ts.meta.generated["poses"] == 1000 and ts.meta.generated["seed"] == 3
    assert main(["tables", "show", str(built_dir)]) == 0
    out = capsys.readouterr().out
    assert "total_flexion" in out and "thumb_total" in out and "1000 poses" in out


def test_build_defaults_to_the_store(capsys, hand, _isolated_store):
    assert main(["tables", "build", "--poses", "1000", "--workers", "1", "--no-progress"]) == 0
    assert "1000 poses" in capsys.readouterr().out
    ts = find_tables(hand)
    assert ts is not None and str(_isolated_store) in str(ts.path)


def test_plot_writes_pngs(built_dir, tmp_path, capsys):
    assert main(["tables", "plot", str(built_dir), "--out", str(tmp_path / "png")]) == 0
    files = capsys.readouterr().out.split()
    assert any(f.endswith("total_flexion.png") for f in files)
    for f in files:
        img = cv2.imread(f)
        assert img is not None and img.shape[0] > 50 and img.shape[1] > 50
    assert default_reference_path().is_file()  # the shipped thesis tables: always compared
    assert any("compare_thumb_total" in f for f in files)


@pytest.mark.parametrize("argv, needle", [
    (["tables", "build", "--poses", "10"], "--poses"),
    (["tables", "build", "--workers", "0"], "--workers"),
    (["tables", "build", "--profile", "no_such_profile"], "no_such_profile"),
    (["tables", "show", "/nonexistent/tables"], "/nonexistent/tables"),
    (["tables", "plot", "/nonexistent/tables", "--out", "/tmp/x"], "not a table-set directory"),
])
def test_bad_input_is_one_line_and_exit_2(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1


def test_show_for_a_profile_without_tables_says_how_to_build_them(capsys):
    # the built-in profiles ship tables; a new user profile has none until `tables build`
    assert main(["profile", "create", "newcomer", "--hand-length", "180", "--hand-breadth", "80"]) == 0
    capsys.readouterr()
    assert main(["tables", "show", "--profile", "newcomer"]) == 2
    err = capsys.readouterr().err.strip()
    assert "tables build" in err and len(err.splitlines()) == 1
