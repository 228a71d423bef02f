"""`glovedrv run --source synthetic` streams to a UDP listener and an OSC receiver (loopback); signals."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from test_daemon_doubles import UdpCollector
from test_reliability_signals import DaemonLog
from test_sinks_net_osc import OscReceiver

from glovedrv.cli.main import main
from glovedrv.sinks.protocol import decode

HAVE_SYNTHETIC = importlib.util.find_spec("glovedrv.capture.synthetic") is not None
HAVE_PIPELINE = importlib.util.find_spec("glovedrv.pipeline") is not None


@pytest.mark.skipif(not HAVE_SYNTHETIC, reason="the synthetic source (glovedrv.capture.synthetic) is not built yet")
@pytest.mark.parametrize("pipeline", ["truth", "estimator"])
def test_run_synthetic_streams_to_udp_and_osc(pipeline, tmp_path, monkeypatch):
    if pipeline == "estimator" and not HAVE_PIPELINE:
        pytest.skip("glovedrv.pipeline (the estimator) is not part of this checkout yet")
    monkeypatch.setenv("GLOVEDRV_RUNTIME_DIR", str(tmp_path / "rt"))
    monkeypatch.setenv("GLOVEDRV_HOME", str(tmp_path / "home"))  # default profiles, not the user's selection
    with UdpCollector() as col, OscReceiver() as osc:
        rc = main(["run", "--source", "synthetic:open_to_fist", "--frames", "20", "--stats-interval", "0",
                   "--pipeline", pipeline, "--sink", f"udp://127.0.0.1:{col.port}",
                   "--sink", f"osc://127.0.0.1:{osc.port}?rate=0"])
        assert rc == 0
        col.wait_for(15)
        assert osc.wait_for("/avatar/parameters/RightIndexCurl")
    pk = [decode(b) for _, b in col.packets]
    assert len(pk) >= 15 and [p.counter for p in pk] == list(range(len(pk)))
    seqs = [p.seq for p in pk]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert all(np.all(np.isfinite(p.angles_deg)) for p in pk)
    assert any(np.abs(p.angles_deg).sum() > 1 for p in pk)  # a real pose, not zeros
    lat = [(t - p.timestamp_ns) / 1e6 for (t, _), p in zip(col.packets, pk, strict=True)]
    assert 0 < np.median(lat) < 1000  # milliseconds (a clock mixed up would show as seconds or negative)
    addrs = {a for a, _ in osc.got}
    assert "/glovedrv/index/pip" in addrs and "/glovedrv/thumb/cm_palmar" in addrs


PLUGIN = '''
import time
import numpy as np
from glovedrv.hookspecs import hookimpl
from glovedrv.interfaces import SourceState
from glovedrv.types import Frame


class Endless:
    name = "endless"

    def __init__(self):
        self._seq = 0
        self.state = SourceState.CLOSED

    def open(self):
        self.state = SourceState.STREAMING

    def read(self, timeout_s=1.0):
        time.sleep(0.01)
        self._seq += 1
        return Frame(np.zeros((8, 8, 3), np.uint8), self._seq, time.monotonic_ns(), "endless")

    def close(self):
        self.state = SourceState.CLOSED


@hookimpl
def glovedrv_register_sources(register):
    register("endless", lambda spec, ctx: Endless())


@hookimpl
def glovedrv_shutdown(reason):
    print("SHUTDOWN-HOOK", reason, flush=True)
'''


def test_sigterm_stops_cleanly_and_sighup_reloads(tmp_path):
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "endless.py").write_text(textwrap.dedent(PLUGIN))
    env = {**os.environ, "GLOVEDRV_RUNTIME_DIR": str(tmp_path / "rt"), "GLOVEDRV_HOME": str(tmp_path / "home")}
    with UdpCollector() as col:
        proc = subprocess.Popen(
            [sys.executable, "-m", "glovedrv", "run", "--plugins-dir", str(tmp_path / "plugins"), "--source",
             "endless", "--pipeline", "truth", "--stats-interval", "0", "--sink", f"udp://127.0.0.1:{col.port}"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        log = DaemonLog(proc, ("reload: profile default_right",))
        try:
            assert col.wait_for(5, timeout_s=120), "daemon did not start streaming"
            proc.send_signal(signal.SIGHUP)
            assert log.events["reload: profile default_right"].wait(120), log.text()[-2000:]
            n = len(col.packets)
            assert col.wait_for(n + 5, timeout_s=120), "no stream after the reload"
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=60)
            out = proc.stdout.read()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        err = log.text()
    assert proc.returncode == 0, err
    assert "stopped (signal SIGTERM)" in err
    assert "SHUTDOWN-HOOK signal SIGTERM" in out
    assert not (tmp_path / "rt" / "glovedrv.sock").exists()
