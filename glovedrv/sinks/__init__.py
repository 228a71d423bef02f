"""Output sinks: UDP (binary / JSON lines), OSC, VMC, virtual HID, OpenGloves.

Each sink is a class with ``open()``, ``send(estimate)`` and ``close()``
(:class:`glovedrv.interfaces.Sink`), built from a ``--sink`` URL by the factory
its module registers (a ``glovedrv_register_sinks`` hookimpl at its end). This module holds the
URL helpers the network sinks share; it imports no sink.
"""

from __future__ import annotations

import ipaddress
import logging
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from glovedrv.errors import SinkError, short_repr

log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
URL_QUOTE_CHARS = 80  # a sink URL quoted in a message is cut to this many characters


def sink_arg(url: str) -> str:
    """``--sink 'URL'`` for error messages, a long URL cut (a 100 KB argument is not echoed whole)."""
    return f"--sink {short_repr(url, URL_QUOTE_CHARS)}"


@dataclass(frozen=True)
class NetTarget:
    """A parsed ``scheme://host:port?query`` sink URL."""

    scheme: str
    host: str
    port: int
    query: dict[str, str]

    @property
    def address(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}://{host}:{self.port}"


def parse_net_url(url: str, *, scheme: str, default_port: int, allowed: tuple[str, ...]) -> NetTarget:
    """Parse ``udp://HOST:PORT?k=v`` (host defaults to 127.0.0.1, port to ``default_port``).

    Unknown query keys, repeated keys and bad ports are :class:`SinkError` naming the URL.
    """
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as e:
        raise SinkError(f"{sink_arg(url)}: {e} (expected {scheme}://HOST:PORT)") from None
    if parts.scheme != scheme:
        raise SinkError(f"{sink_arg(url)}: expected a {scheme}:// URL")
    if parts.path not in ("", "/"):
        raise SinkError(f"{sink_arg(url)}: unexpected path {short_repr(parts.path)} (expected {scheme}://HOST:PORT)")
    q = parse_qs(parts.query, keep_blank_values=True, strict_parsing=False)
    query: dict[str, str] = {}
    for k, vals in q.items():
        if k not in allowed:
            raise SinkError(f"{sink_arg(url)}: unknown option {short_repr(k)} (allowed: {', '.join(allowed)})")
        if len(vals) != 1:
            raise SinkError(f"{sink_arg(url)}: option {short_repr(k)} given more than once")
        query[k] = vals[0]
    if port == 0:
        raise SinkError(f"{sink_arg(url)}: port 0 is not a destination")
    host = parts.hostname or DEFAULT_HOST
    check_host(url, host)
    return NetTarget(scheme, host, port or default_port, query)


def check_host(url: str, host: str) -> None:
    """A sink's host must be an IP address or a name that resolves now: ``udp://999.1.1.1:9301`` or a typo
    in a host name is refused at start (SinkError), not streamed into the void."""
    try:
        ipaddress.ip_address(host.split("%")[0])
        return
    except ValueError:
        pass
    if host.replace(".", "").isdigit():
        raise SinkError(f"{sink_arg(url)}: {short_repr(host)} is not an IPv4 address (four numbers 0..255)")
    try:
        socket.getaddrinfo(host, None, type=socket.SOCK_DGRAM)
    except (OSError, UnicodeError) as e:
        raise SinkError(f"{sink_arg(url)}: cannot resolve host {short_repr(host)} "
                        f"({getattr(e, 'strerror', None) or e}); check the spelling") from None


def check_folder(url: str, path: str) -> None:
    """A sink writing to ``path`` needs its folder to exist: refused at start (SinkError) otherwise."""
    folder = Path(path).expanduser().parent
    if not folder.is_dir():
        raise SinkError(f"{sink_arg(url)}: folder {short_repr(str(folder), URL_QUOTE_CHARS)} does not exist "
                        "(create it first)")


def is_loopback(host: str) -> bool:
    """True when every address ``host`` resolves to is a loopback address."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_DGRAM)
    except OSError:
        return False
    addrs = {i[4][0] for i in infos}
    return bool(addrs) and all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addrs)


def open_udp_socket(target: NetTarget, *, name: str) -> tuple[socket.socket, tuple]:
    """A non-blocking UDP socket and the resolved destination; warns for non-loopback hosts."""
    try:
        infos = socket.getaddrinfo(target.host, target.port, type=socket.SOCK_DGRAM)
    except OSError as e:
        raise SinkError(f"{name}: cannot resolve host {target.host!r} ({e}); check the --sink URL") from None
    family, stype, proto, _, addr = infos[0]
    loopback = is_loopback(target.host)
    if not loopback:
        log.warning("%s: sending to non-loopback address %s: hand data leaves this machine unencrypted "
                    "(see SECURITY.md)", name, addr[0])
    sock = socket.socket(family, stype, proto)
    try:
        if loopback:  # else the first sendto binds 0.0.0.0:<port>, a socket reachable from the network
            sock.bind(("::1", 0, 0, 0) if family == socket.AF_INET6 else ("127.0.0.1", 0))
        sock.setblocking(False)
    except OSError as e:
        sock.close()
        raise SinkError(f"{name}: cannot open a loopback UDP socket ({e.strerror or e})") from None
    return sock, addr


def float_option(where: str, key: str, raw: str | None, default: float, *, lo: float, hi: float) -> float:
    """A sink URL's numeric option: ``default`` when absent, else a number within lo..hi (SinkError naming
    ``where`` and the option otherwise)."""
    if raw is None:
        return default
    try:
        v = float(raw)
    except ValueError:
        raise SinkError(f"{where}: option {key}={short_repr(raw)} must be a number") from None
    if not lo <= v <= hi:
        raise SinkError(f"{where}: option {key}={short_repr(raw)} must be within {lo:g}..{hi:g}")
    return v


def query_float(target: NetTarget, key: str, default: float, *, lo: float, hi: float) -> float:
    return float_option(target.address, key, target.query.get(key), default, lo=lo, hi=hi)


class RateLimiter:
    """At most ``rate_hz`` events per second on average, without dropping frames of a source at that rate.

    Fed with the frames' capture timestamps (so the pipeline's varying processing time is not
    jitter). An event is allowed when it comes no earlier than half a period before it is due;
    the next one is then due one period after the *due time* (not after the event), so a source
    at the rate passes whole while its timestamps jitter by less than a quarter period either
    way. An event more than a period late restarts the schedule from itself (no catch-up burst),
    as does a clock that went back (a new source). ``rate_hz = 0`` allows everything.
    """

    def __init__(self, rate_hz: float) -> None:
        self.period_ns = int(1e9 / rate_hz) if rate_hz > 0 else 0
        self._due_ns: int | None = None

    def allow(self, t_ns: int) -> bool:
        due, p = self._due_ns, self.period_ns
        if not p:
            self._due_ns = t_ns
            return True
        if due is not None and t_ns < due - 2 * p:
            due = None  # the clock went back
        if due is not None and t_ns < due - p // 2:
            return False
        self._due_ns = (due if due is not None and t_ns - due < p else t_ns) + p
        return True

    def stretch(self, min_period_ns: int) -> None:
        """Make the period at least ``min_period_ns`` (a serial line that cannot carry more), from the last event."""
        new = max(self.period_ns, int(min_period_ns))
        if self._due_ns is not None:
            self._due_ns += new - self.period_ns
        self.period_ns = new


class HandGate:
    """What the rate-capped sinks let through: per hand a :class:`RateLimiter`, and a change of "hand present"
    (lost / back) at once, whatever the rate. Hands are kept apart so two hands in one stream each get the rate."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.limiters: dict[str, RateLimiter] = {}
        self._present: dict[str, bool] = {}

    def admit(self, estimate: Any) -> bool:
        """True when ``estimate`` is to be sent (then remembered as the hand's last state)."""
        hand = estimate.hand
        lim = self.limiters.get(hand)
        if lim is None:
            lim = self.limiters[hand] = RateLimiter(self.rate_hz)
        changed = self._present.get(hand) != estimate.hand_present
        if not lim.allow(int(estimate.timestamp_ns)) and not changed:
            return False
        self._present[hand] = estimate.hand_present
        return True


class DatagramSink:
    """What the UDP and OSC sinks share: one UDP socket to ``self.target``, opened by ``open()``.

    Subclasses set ``self.target`` and ``self.name`` and call :meth:`_send_datagram`.
    """

    target: NetTarget
    name: str

    def __init__(self) -> None:
        self._sock: socket.socket | None = None
        self._addr: tuple = ()
        self.sent = 0

    def open(self) -> None:
        if self._sock is None:
            self._sock, self._addr = open_udp_socket(self.target, name=self.name)

    def _check_open(self) -> None:
        if self._sock is None:
            from glovedrv.errors import SinkError

            raise SinkError(f"{self.name}: send() before open()")

    def _send_datagram(self, data: bytes, what: str) -> None:
        """Send one datagram; a full buffer or a send error is a SinkError, nobody listening is not."""
        from glovedrv.errors import SinkError

        assert self._sock is not None
        try:
            self._sock.sendto(data, self._addr)
        except BlockingIOError:
            raise SinkError(f"{self.name}: socket buffer full, {what} dropped") from None
        except ConnectionRefusedError:  # ICMP from an earlier datagram on some stacks: nobody listening
            return
        except OSError as e:
            raise SinkError(f"{self.name}: send failed ({e.strerror or e})") from None
        self.sent += 1

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> DatagramSink:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
