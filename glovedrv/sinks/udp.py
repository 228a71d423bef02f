"""UDP sink: one datagram per estimate, binary (glovedrv.sinks.protocol) or one JSON line.

``udp://HOST:PORT`` (binary, default) or ``udp://HOST:PORT?format=json``. HOST
defaults to 127.0.0.1; a non-loopback host is allowed but logged as a warning.
Datagrams are sent unconnected and non-blocking: no listener is not an error
(UDP is fire-and-forget); a full socket buffer raises SinkError for that frame.
"""

from __future__ import annotations

import json
import logging
import time

from glovedrv.errors import SinkError
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.sinks import DatagramSink, NetTarget, parse_net_url
from glovedrv.sinks.protocol import encode
from glovedrv.types import Estimate

log = logging.getLogger(__name__)

DEFAULT_PORT = 9301
FORMATS = ("binary", "json")


def estimate_json_line(est: Estimate, counter: int = 0) -> bytes:
    """The estimate JSON (docs/conventions.md) plus ``timestamp_ns`` (capture time, monotonic) and ``packet``
    (this sink's datagram counter), newline-terminated."""
    d = est.to_json_dict()
    d["timestamp_ns"] = int(est.timestamp_ns)
    d["packet"] = int(counter)
    return (json.dumps(d, separators=(",", ":")) + "\n").encode()


class UdpSink(DatagramSink):
    """Sends each estimate as one UDP datagram."""

    nonblocking = True  # a non-blocking socket: the daemon may send inline, on the pipeline thread (sinkworker.py)

    def __init__(self, url: str) -> None:
        super().__init__()
        self.target: NetTarget = parse_net_url(url, scheme="udp", default_port=DEFAULT_PORT, allowed=("format",))
        self.format = self.target.query.get("format", "binary")
        if self.format not in FORMATS:
            raise SinkError(f"{url}: format={self.format!r} is not one of {', '.join(FORMATS)}")
        self.name = self.target.address + ("?format=json" if self.format == "json" else "")

    def send(self, estimate: Estimate) -> None:
        self._check_open()
        counter = self.sent & 0xFFFFFFFF
        if self.format == "binary":
            lat_us = (time.monotonic_ns() - estimate.timestamp_ns) // 1000
            data = encode(estimate, counter, lat_us if 0 <= lat_us < 60_000_000 else None)
        else:
            data = estimate_json_line(estimate, counter)
        self._send_datagram(data, "datagram")


def make_udp_sink(url: str, ctx: object = None) -> UdpSink:
    return UdpSink(url)


@hookimpl
def glovedrv_register_sinks(register: Register) -> None:
    """Built-in plugin: ``--sink udp://HOST:PORT`` (docs/protocol.md)."""
    register("udp", make_udp_sink)
