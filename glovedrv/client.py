"""Consume the glovedrv UDP stream: decode a datagram, receive with loss / reorder / restart accounting.

What a program that reads ``glovedrv run --sink udp://...`` needs (docs/protocol.md)::

    from glovedrv.client import Receiver

    with Receiver(port=9301) as rx:
        for d in rx:                       # one Datagram per estimate
            print(d.seq, d.hand, d.angles_deg[1])   # index finger: mp_flex, mp_abd, pip, dip (deg)
        print(rx.stats.summary_line())

- :func:`decode_datagram` turns one datagram (binary packet or JSON line) into a
  :class:`Datagram`, or raises :class:`DatagramError` (a ``ValueError``) saying why not.
- :class:`StreamStats` accounts a stream: **lost** from the per-sink packet counter
  (a packet that arrives late fills its gap again: reordering is not loss),
  **late** / **duplicates**, frames the **sender skipped** (``seq`` gaps not
  explained by lost packets), **restarts** (the counter goes back while the sender's
  capture clock moves on -- at any counter value), and latency twice: on this host
  (receive time minus capture time, same clock only) and as the sender measured it
  (``sender_latency_us``, valid across hosts).
- :class:`Receiver` owns a bound UDP socket (127.0.0.1 by default) and feeds the stats.
"""

from __future__ import annotations

import json
import logging
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np

from glovedrv.joints import FINGERS, JOINTS, AnglesDeg
from glovedrv.pose import WristPose
from glovedrv.sinks.protocol import MAGIC, PacketError, decode
from glovedrv.types import Estimate, FingerState

log = logging.getLogger(__name__)

DEFAULT_PORT = 9301
FORMATS = ("auto", "binary", "json")
MAX_PLAUSIBLE_LATENCY_NS = 60_000_000_000
_WRAP = 1 << 32
_REORDER_WINDOW = 1024  # a packet this many counts behind the newest can still fill its gap


class DatagramError(ValueError):
    """A datagram that is not a glovedrv estimate (binary packet or JSON line)."""


@dataclass(frozen=True)
class Datagram:
    """One decoded estimate datagram. ``angles_deg`` is (5, 4) float64, degrees, the standard joint order."""

    format: str  # "binary" | "json"
    packet: int  # the sink's datagram counter (uint32, wraps): gaps are network loss
    seq: int  # the frame's sequence number: gaps not explained by loss are frames the sender skipped
    timestamp_ns: int  # capture time on the sender's CLOCK_MONOTONIC
    sender_latency_us: int | None  # capture -> datagram built, measured on the sender (binary only)
    hand: str  # "right" | "left"
    hand_present: bool  # False = "hand lost"
    angles_deg: AnglesDeg
    wrist: WristPose | None
    fingers: dict[str, FingerState]

    def to_estimate(self) -> Estimate:
        return Estimate(self.seq, self.timestamp_ns, self.hand, self.angles_deg, self.wrist, self.fingers,
                        hand_present=self.hand_present)

    def to_json_dict(self) -> dict[str, Any]:
        """The estimate JSON plus ``timestamp_ns``, ``packet`` and (when known) ``sender_latency_us``."""
        d = self.to_estimate().to_json_dict()
        d["timestamp_ns"] = self.timestamp_ns
        d["packet"] = self.packet
        if self.sender_latency_us is not None:
            d["sender_latency_us"] = self.sender_latency_us
        return d


def decode_datagram(data: bytes, fmt: str = "auto") -> Datagram:
    """Decode one datagram; ``fmt`` auto picks binary by the magic bytes. :class:`DatagramError` if invalid."""
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    if fmt == "binary" or (fmt == "auto" and data[:4] == MAGIC):
        try:
            p = decode(data)
        except PacketError as e:
            raise DatagramError(str(e)) from None
        return Datagram("binary", p.counter, p.seq, p.timestamp_ns, p.sender_latency_us, p.hand,
                        p.hand_present, p.angles_deg, p.wrist, p.fingers)
    try:
        d = json.loads(data)
    except (ValueError, UnicodeDecodeError) as e:
        raise DatagramError(f"neither a glovedrv packet nor JSON ({e})") from None
    if not isinstance(d, dict) or "seq" not in d or "angles_deg" not in d:
        raise DatagramError("JSON datagram is not an estimate (no seq / angles_deg)")
    return _from_json(d)


def _is_uint(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 1 << 64


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)


def _from_json(d: dict[str, Any]) -> Datagram:
    """A JSON estimate as a Datagram; DatagramError for fields a consumer cannot use (anyone can send one)."""
    if not _is_uint(d["seq"]) or ("packet" in d and not _is_uint(d["packet"])):
        raise DatagramError("JSON estimate: seq / packet must be integers >= 0")
    if "timestamp_ns" in d:
        if not _is_uint(d["timestamp_ns"]):
            raise DatagramError("JSON estimate: timestamp_ns must be an integer >= 0")
        ts = int(d["timestamp_ns"])
    else:
        t = d.get("t", 0)
        if not _is_number(t) or not 0 <= t < 1e10:
            raise DatagramError("JSON estimate: t must be a number of seconds")
        ts = round(float(t) * 1e9)
    hand = d.get("hand")
    if hand not in ("right", "left"):
        raise DatagramError("JSON estimate: hand must be 'right' or 'left'")
    ang, fin = d["angles_deg"], d.get("fingers")
    angles = np.zeros((5, 4))
    fingers: dict[str, FingerState] = {}
    for i, f in enumerate(FINGERS):
        a = ang.get(f) if isinstance(ang, dict) else None
        st = fin.get(f) if isinstance(fin, dict) else None
        if not isinstance(a, dict) or not all(_is_number(a.get(j)) for j in JOINTS[f]):
            raise DatagramError(f"JSON estimate: angles_deg.{f} must map {', '.join(JOINTS[f])} to numbers")
        angles[i] = [float(a[j]) for j in JOINTS[f]]
        if not isinstance(st, dict) or not isinstance(st.get("visible"), bool):
            raise DatagramError(f"JSON estimate: fingers.{f} must be an object with a boolean visible")
        conf = st.get("confidence", 0.0)
        fingers[f] = FingerState(st["visible"], str(st.get("source", "other")),
                                 min(max(float(conf), 0.0), 1.0) if _is_number(conf) else 0.0)
    wrist = None
    w = d.get("wrist")
    if isinstance(w, dict):
        pos, rot = w.get("position_mm"), w.get("rotation_deg")
        if isinstance(pos, list) and isinstance(rot, list) and len(pos) == len(rot) == 3 \
                and all(_is_number(v) for v in pos + rot):
            wrist = WristPose(tuple(float(v) for v in pos), tuple(float(v) for v in rot))  # type: ignore[arg-type]
    packet = int(d.get("packet", d["seq"])) & (_WRAP - 1)
    return Datagram("json", packet, int(d["seq"]), ts, None, hand, d.get("hand_present", True) is not False,
                    angles, wrist, fingers)


def _percentiles(v: list[float]) -> dict[str, float] | None:
    if not v:
        return None
    a = np.asarray(v)
    p50, p99 = np.percentile(a, [50, 99])
    return {"p50": round(float(p50), 3), "p99": round(float(p99), 3), "max": round(float(a.max()), 3)}


class StreamStats:
    """Loss, reordering, duplicates, sender skips, restarts and latency of one stream (one sender)."""

    def __init__(self) -> None:
        self.received = 0
        self.lost = 0  # packets missing from the counter sequence (less those that arrived late)
        self.late = 0  # arrived after a later packet and filled its gap (reordered)
        self.duplicates = 0
        self.bad = 0  # not a glovedrv datagram (the caller counts them)
        self.skipped_frames = 0  # seq gaps not explained by lost packets
        self.restarts = 0
        self.latency_ms: list[float] = []  # this host: receive time - capture time (same clock only)
        self.sender_latency_ms: list[float] = []  # as the sender measured it
        self._top: int | None = None  # newest counter
        self._top_seq = 0
        self._top_ts = 0
        self._missing: set[int] = set()

    def _reset(self, counter: int, seq: int, ts: int) -> None:
        self._top, self._top_seq, self._top_ts = counter, seq, ts
        self._missing.clear()

    def add(self, d: Datagram, recv_ns: int) -> float | None:
        """Account one datagram; returns its latency on this host in ms, or None when the clocks differ."""
        self.received += 1
        if d.sender_latency_us is not None:
            self.sender_latency_ms.append(d.sender_latency_us / 1000.0)
        lat = self._latency(d.timestamp_ns, recv_ns)
        counter, seq, ts = d.packet & (_WRAP - 1), d.seq, d.timestamp_ns
        if self._top is None:
            self._reset(counter, seq, ts)
            return lat
        ahead = (counter - self._top) % _WRAP
        if 0 < ahead < _WRAP // 2:  # newer: the packets in between are missing (for now)
            self.lost += ahead - 1
            for k in range(1, min(ahead, _REORDER_WINDOW)):
                self._missing.add((self._top + k) % _WRAP)
            if len(self._missing) > _REORDER_WINDOW:
                floor = (counter - _REORDER_WINDOW) % _WRAP
                self._missing = {c for c in self._missing if (c - floor) % _WRAP < _REORDER_WINDOW}
            self.skipped_frames += max(seq - self._top_seq - ahead, 0)
            self._top, self._top_seq, self._top_ts = counter, seq, ts
        elif ts > self._top_ts:  # counter went back (or stayed) while the capture clock moved on: a new sender
            self.restarts += 1
            self._reset(counter, seq, ts)
        elif counter in self._missing:
            self._missing.discard(counter)
            self.lost -= 1
            self.late += 1
        else:
            self.duplicates += 1
        return lat

    def _latency(self, timestamp_ns: int, recv_ns: int) -> float | None:
        lat = recv_ns - timestamp_ns
        if not 0 <= lat < MAX_PLAUSIBLE_LATENCY_NS:
            return None
        ms = lat / 1e6
        self.latency_ms.append(ms)
        return ms

    def summary(self) -> dict[str, Any]:
        expected = self.received - self.duplicates + self.lost
        return {"received": self.received, "lost": self.lost,
                "loss_percent": round(100.0 * self.lost / expected, 3) if expected else 0.0,
                "late": self.late, "duplicates": self.duplicates, "bad": self.bad,
                "skipped_frames": self.skipped_frames, "restarts": self.restarts,
                "latency_ms": _percentiles(self.latency_ms),
                "sender_latency_ms": _percentiles(self.sender_latency_ms)}

    def summary_line(self) -> str:
        s = self.summary()
        lat, snd = s["latency_ms"], s["sender_latency_ms"]
        lat_s = (f"latency p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms, max {lat['max']:.2f} ms" if lat
                 else "latency n/a (no packets, or the sender's clock is not this host's)")
        snd_s = (f"sender latency p50 {snd['p50']:.2f} ms, p99 {snd['p99']:.2f} ms" if snd
                 else "sender latency n/a")
        return (f"received {s['received']}, lost {s['lost']} ({s['loss_percent']:.2f} %), late {s['late']}, "
                f"duplicates {s['duplicates']}, bad {s['bad']}, sender skipped {s['skipped_frames']} frames, "
                f"restarts {s['restarts']}; {lat_s}; {snd_s}")


class Receiver:
    """A bound UDP socket that yields :class:`Datagram` objects and keeps :class:`StreamStats`.

    Invalid datagrams are counted (``stats.bad``) and logged (the first three), never raised.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, *, fmt: str = "auto") -> None:
        if fmt not in FORMATS:
            raise ValueError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
        self.host, self.port, self.format = host, port, fmt
        self.stats = StreamStats()
        self.last_latency_ms: float | None = None  # of the newest datagram, this host's clock
        self.last_recv_ns = 0
        self._sock: socket.socket | None = None

    def open(self) -> None:
        """Bind the socket (``OSError`` when the port is taken); ``port=0`` picks a free one (see ``port``)."""
        if self._sock is not None:
            return
        infos = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_DGRAM)
        sock = socket.socket(infos[0][0], socket.SOCK_DGRAM)
        try:
            sock.bind(infos[0][4])
        except OSError:
            sock.close()
            raise
        self.port = sock.getsockname()[1]
        self._sock = sock

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> Receiver:
        self.open()
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def recv(self, timeout_s: float | None = 0.2) -> Datagram | None:
        """The next valid datagram, or None when ``timeout_s`` passed without one (or only invalid ones came)."""
        if self._sock is None:
            raise RuntimeError("Receiver.recv() before open()")
        self._sock.settimeout(timeout_s)
        try:
            data = self._sock.recv(65536)
        except TimeoutError:
            return None
        self.last_recv_ns = time.monotonic_ns()
        try:
            d = decode_datagram(data, self.format)
        except DatagramError as e:
            self.stats.bad += 1
            if self.stats.bad <= 3:
                log.warning("bad datagram (%d bytes): %s", len(data), e)
            return None
        self.last_latency_ms = self.stats.add(d, self.last_recv_ns)
        return d

    def __iter__(self) -> Iterator[Datagram]:
        """Datagrams until the socket is closed (blocking; stop with ``break`` or Ctrl-C)."""
        while self._sock is not None:
            d = self.recv(None)
            if d is not None:
                yield d
