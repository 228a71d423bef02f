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


def test_the_frame_cache_round_trips_features_without_pickle(tmp_path, hand, camera):
    import pickle

    import numpy as np

    from glovedrv.bench import _cache
    from glovedrv.features.frontend import FrontEnd
    from glovedrv.pose import Pose, WristPose
    from glovedrv.render import RenderOptions, SyntheticCamera
    from glovedrv.types import Frame

    r = SyntheticCamera(hand, camera, RenderOptions(seed=1)).render(Pose(np.full((5, 4), 20.0), WristPose()), seq=0)
    feat = FrontEnd(hand, camera).extract(Frame(r.image, 0, 0))
    assert feat.marker is not None and feat.silhouette is not None
    data = [(feat, r.angles_deg.copy(), {"note": "x", "n": (1, 2.5, None)})]
    _cache.save(tmp_path / "e.npz", data)
    (got_feat, got_angles, extra), = _cache.load(tmp_path / "e.npz")
    assert type(got_feat) is type(feat) and got_feat.silhouette == feat.silhouette
    np.testing.assert_array_equal(got_feat.marker.rotation, feat.marker.rotation)
    np.testing.assert_array_equal(got_feat.tips_px, feat.tips_px)  # NaN where hidden, kept
    np.testing.assert_array_equal(got_angles, r.angles_deg)
    assert extra == {"note": "x", "n": (1, 2.5, None)} and got_feat.image_size == feat.image_size
    # a file that is not a cache entry (here: a pickle) is refused, never unpickled
    (tmp_path / "p.npz").write_bytes(pickle.dumps(data))
    assert _cache.load(tmp_path / "p.npz") is None
    assert _cache.load(tmp_path / "missing.npz") is None
    # a truncated entry (a writer killed mid-file) reads as missing, and is rebuilt
    whole = (tmp_path / "e.npz").read_bytes()
    for cut in (len(whole) // 2, 40):
        (tmp_path / "t.npz").write_bytes(whole[:cut])
        assert _cache.load(tmp_path / "t.npz") is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.npz", "p.npz", "t.npz"]  # no temporary file left
    assert "_cache" not in bench.available()


def test_the_perf_bench_compares_two_sides_in_one_table():
    import pytest

    from glovedrv.bench import perf

    assert bench.takes_option("perf", "--against") and bench.takes_option("perf", "--repeats")
    assert not bench.takes_option("fk", "--against")
    with pytest.raises(SystemExit) as e:
        perf.main(["--figures", "start,nope"])
    assert e.value.code == 2
    with perf.against(sys.executable) as old:  # another checkout's python: used as it is
        assert old.python == sys.executable and old.env == {}
    new = perf.Side("new", sys.executable)
    out = perf.table([old, new], {old.name: {"rss_mib": [500.0, 560.0, 570.0]}, new.name: {"rss_mib": [190.0, 180.0,
                                                                                                         200.0]}})
    row = next(line for line in out.splitlines() if line.startswith("daemon RSS"))
    assert row.split()[-4:] == ["190.00", "0.34", "<=", "200"] and "560.00" in row  # medians and their ratio
    # the daemon bench's realtime line, as it prints it
    line = ("  realtime #1: 29.9 fps, latency p50 4.13 ms p99 7.25 ms (capture->sendto p50 3.90 ms, of which "
            "pipeline 3.50 ms, 3.20 ms CPU), CPU 18.9 % of one core (0.5 % reading frames, 18.4 % counted)")
    m = perf.DAEMON_LINE.search(line)
    assert m is not None and (m[1], m[2], m[3]) == ("4.13", "7.25", "18.9")
