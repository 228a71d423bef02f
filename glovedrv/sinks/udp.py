"""UDP sink: one datagram per estimate, binary (glovedrv.sinks.protocol) or one JSON line.

``udp://HOST:PORT`` (binary, default) or ``udp://HOST:PORT?format=json``. HOST
defaults to 127.0.0.1; a non-loopback host is allowed but logged as a warning.
Datagrams are sent unconnected and non-blocking: no listener is not an error
(UDP is fire-and-forget); a full socket buffer raises SinkError for that frame.
"""

from __future__ import annotations

import json
import logging
import socket
import time

from glovedrv.errors import SinkError
from glovedrv.sinks import NetTarget, open_udp_socket, parse_net_url
from glovedrv.sinks.protocol import encode
from glovedrv.types import Estimate

log = logging.getLogger(__name__)

DEFAULT_PORT = 9301
FORMATS = ("binary", "json")


def estimate_json_line(est: Estimate, counter: int = 0) -> bytes:
    """The CONVENTIONS estimate JSON plus ``timestamp_ns`` (capture time, monotonic) and ``packet``
    (this sink's datagram counter), newline-terminated."""
    d = est.to_json_dict()
    d["timestamp_ns"] = int(est.timestamp_ns)
    d["packet"] = int(counter)
    return (json.dumps(d, separators=(",", ":")) + "\n").encode()


class UdpSink:
    """Sends each estimate as one UDP datagram."""

    def __init__(self, url: str) -> None:
        self.target: NetTarget = parse_net_url(url, scheme="udp", default_port=DEFAULT_PORT, allowed=("format",))
        self.format = self.target.query.get("format", "binary")
        if self.format not in FORMATS:
            raise SinkError(f"{url}: format={self.format!r} is not one of {', '.join(FORMATS)}")
        self.name = self.target.address + ("?format=json" if self.format == "json" else "")
        self._sock: socket.socket | None = None
        self._addr: tuple = ()
        self.sent = 0

    def open(self) -> None:
        if self._sock is None:
            self._sock, self._addr = open_udp_socket(self.target, name=self.name)

    def send(self, estimate: Estimate) -> None:
        if self._sock is None:
            raise SinkError(f"{self.name}: send() before open()")
        counter = self.sent & 0xFFFFFFFF
        if self.format == "binary":
            lat_us = (time.monotonic_ns() - estimate.timestamp_ns) // 1000
            data = encode(estimate, counter, lat_us if 0 <= lat_us < 60_000_000 else None)
        else:
            data = estimate_json_line(estimate, counter)
        try:
            self._sock.sendto(data, self._addr)
        except BlockingIOError:
            raise SinkError(f"{self.name}: socket buffer full, datagram dropped") from None
        except ConnectionRefusedError:  # ICMP from an earlier datagram on some stacks: nobody listening
            return
        except OSError as e:
            raise SinkError(f"{self.name}: send failed ({e.strerror or e})") from None
        self.sent += 1

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> UdpSink:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_udp_sink(url: str, ctx: object = None) -> UdpSink:
    return UdpSink(url)
