"""The short soak in CI: tools/soak.py with every sink kind on, 400 frames.

The long run (100,000 frames) is a benchmark script, not a test: docs/reliability.md has
its figures. What must hold here: no crash, zero NaN, every consumer got records and none
was malformed, the fd count flat, RSS flat-ish after warm-up, nothing left behind.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

TOOL = Path(__file__).resolve().parents[1] / "tools" / "soak.py"


def test_short_soak_with_all_sinks():
    p = subprocess.run([sys.executable, str(TOOL), "--frames", "400", "--warmup", "150", "--json"],
                       capture_output=True, text=True, timeout=120)
    r = json.loads(p.stdout.strip().splitlines()[-1])
    assert p.returncode == 0, r
    assert r["crashes"] == 0 and r["exit_code"] == 0, r["stderr_tail"]
    assert r["nan"] == 0
    assert all(n > 200 for n in r["received"].values()), r["received"]
    assert not any(r["bad_records"].values()), r["bad_records"]
    assert all(s["failures"] == 0 and s["state"] == "ok" for s in r["sinks"].values()), r["sinks"]
    assert r["pipeline_errors"] == 0 and r["source_errors"] == 0
    assert r["fds"]["end"] <= r["fds"]["start"] + 1, r["fds"]
    assert r["rss_mib"]["end"] - r["rss_mib"]["start"] < 8.0, r["rss_mib"]
    assert r["leftovers"] == []
