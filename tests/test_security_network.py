"""Security: loopback by default, a warning otherwise, and no socket reachable from the network."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_daemon_doubles import UdpCollector

from glovedrv.cli.cmd_listen import DEFAULT_PORT
from glovedrv.cli.cmd_run import DEFAULT_SINK
from glovedrv.cli.main import build_parser
from glovedrv.sinks import is_loopback, parse_net_url
from glovedrv.sinks.osc import OscSink
from glovedrv.sinks.udp import UdpSink


def test_every_network_default_is_loopback():
    assert DEFAULT_SINK == "udp://127.0.0.1:9301"
    for url, scheme, port in (("udp://", "udp", 9301), ("udp://:9400", "udp", 9301), ("osc://", "osc", 9000)):
        t = parse_net_url(url, scheme=scheme, default_port=port, allowed=())
        assert t.host == "127.0.0.1", url
    assert UdpSink("udp://").target.host == "127.0.0.1" and OscSink("osc://").target.host == "127.0.0.1"
    args = build_parser().parse_args(["listen"])
    assert args.host == "127.0.0.1" and args.port == DEFAULT_PORT
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("192.0.2.1") and not is_loopback("0.0.0.0") and not is_loopback("no-such-host.invalid")


@pytest.mark.parametrize("make", [lambda: UdpSink("udp://192.0.2.1:9301"), lambda: OscSink("osc://192.0.2.1:9000"),
                                  lambda: UdpSink("udp://[2001:db8::1]:9301")])
def test_non_loopback_destinations_are_warned_about_naming_the_sink(make, caplog):
    sink = make()
    with caplog.at_level(logging.WARNING, logger="glovedrv.sinks"):
        try:
            sink.open()
        except Exception as e:  # noqa: BLE001 - a host without IPv6 may refuse the socket itself
            pytest.skip(f"cannot open a socket for {sink.name}: {e}")
        finally:
            sink.close()
    assert f"{sink.name}: sending to non-loopback address" in caplog.text and "SECURITY.md" in caplog.text


def test_a_loopback_sink_socket_is_bound_to_loopback_only():
    with UdpCollector() as col:
        for sink in (UdpSink(f"udp://127.0.0.1:{col.port}"), OscSink(f"osc://localhost:{col.port}")):
            sink.open()
            try:
                host = sink._sock.getsockname()[0]
                assert ipaddress_is_loopback(host), f"{sink.name}: bound to {host}"
            finally:
                sink.close()


def ipaddress_is_loopback(host: str) -> bool:
    import ipaddress

    return ipaddress.ip_address(host).is_loopback


def _sockets_of(pid: int) -> dict[str, list[tuple[str, str]]]:
    """{proto: [(local address hex, state hex)]} for the sockets process ``pid`` holds."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out: dict[str, list[tuple[str, str]]] = {}
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        p = Path(f"/proc/{pid}/net/{proto}")
        if not p.exists():
            continue
        for line in p.read_text().splitlines()[1:]:
            f = line.split()
            if f[9] in inodes:
                out.setdefault(proto, []).append((f[1], f[3]))
    return out


@pytest.mark.skipif(not Path("/proc/self/net/udp").exists(), reason="needs Linux /proc/net")
def test_the_running_daemon_listens_on_nothing_and_sends_from_loopback(tmp_path):
    env = {**os.environ, "GLOVEDRV_RUNTIME_DIR": str(tmp_path / "rt"), "GLOVEDRV_HOME": str(tmp_path / "home")}
    with UdpCollector() as col:
        proc = subprocess.Popen([sys.executable, "-m", "glovedrv", "run", "--source", "synthetic",
                                 "--pipeline", "truth", "--stats-interval", "0", "--sink", f"udp://127.0.0.1:{col.port}",
                                 "--sink", f"osc://localhost:{col.port}"],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            assert col.wait_for(20, timeout_s=120), "daemon did not stream"
            end = time.monotonic() + 120  # both sinks have sent (so both sockets exist); a failure bound only
            while not {b[:4] for _, b in col.packets} >= {b"GLVD", b"#bun"} and time.monotonic() < end:
                time.sleep(0.01)
            socks = _sockets_of(proc.pid)
        finally:
            proc.terminate()
            proc.communicate(timeout=60)
    assert not socks.get("tcp") and not socks.get("tcp6"), socks  # no TCP socket at all, so none listening
    udp = socks.get("udp", []) + socks.get("udp6", [])
    assert len(udp) >= 2, socks
    for local, _state in udp:
        ip_hex = local.split(":")[0]
        assert ip_hex in ("0100007F", "00000000000000000000000001000000"), f"UDP socket bound to {local}"
