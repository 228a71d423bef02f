"""``glovedrv listen``: the reference consumer of the UDP stream (docs/protocol.md).

Receives binary or JSON-lines datagrams, prints or records them, and reports
loss (gaps in the per-sink packet counter), frames the sender skipped (gaps in
``seq``) and latency (packet capture timestamp vs receive time; meaningful on
the same host, where both are CLOCK_MONOTONIC).
"""

from __future__ import annotations

import argparse
import json
import logging
import socket
import sys
import time
from typing import IO, Any

import numpy as np

from glovedrv.errors import UsageError
from glovedrv.joints import FINGERS

log = logging.getLogger(__name__)

DEFAULT_PORT = 9301
MAX_PLAUSIBLE_LATENCY_NS = 60_000_000_000


def register(sub: Any) -> None:
    p = sub.add_parser("listen", help="receive and show the UDP stream (reports loss and latency)",
                       description="Reference consumer of `glovedrv run --sink udp://...`.")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"UDP port (default {DEFAULT_PORT})")
    p.add_argument("--format", choices=("auto", "binary", "json"), default="auto",
                   help="packet format (default auto: by the first bytes of each datagram)")
    p.add_argument("--record", metavar="FILE", help="append every estimate as one JSON line to FILE")
    p.add_argument("--count", type=int, metavar="N", help="stop after N packets")
    p.add_argument("--duration", type=float, metavar="SECONDS", help="stop after this many seconds")
    p.add_argument("--json", action="store_true", help="print each estimate as a JSON line (default: a short line)")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing per packet, only the summary")
    p.add_argument("--report-interval", type=float, default=0.0, metavar="SECONDS",
                   help="also print the summary to stderr this often (0 = only at the end)")
    p.set_defaults(func=run)


class StreamStats:
    """Loss, reordering, skipped frames and latency of one stream."""

    def __init__(self) -> None:
        self.received = 0
        self.lost = 0
        self.late = 0  # arrived after a later packet (reordered) or duplicated
        self.bad = 0
        self.skipped_frames = 0
        self.restarts = 0
        self._last_counter: int | None = None
        self._last_seq: int | None = None
        self.latency_ms: list[float] = []

    def add(self, counter: int, seq: int, timestamp_ns: int, recv_ns: int) -> float | None:
        """Account one packet; returns its latency in ms, or None when the clocks do not match."""
        self.received += 1
        if self._last_counter is not None:
            d = (counter - self._last_counter) % (1 << 32)
            if d == 0 or d >= (1 << 31):
                behind = (1 << 32) - d if d else 0
                if behind > 1000:  # the sender restarted
                    self.restarts += 1
                    self._last_counter, self._last_seq = counter, seq
                else:
                    self.late += 1
                    return self._latency(timestamp_ns, recv_ns)
            else:
                self.lost += d - 1
        if self._last_seq is not None and seq > self._last_seq:
            self.skipped_frames += seq - self._last_seq - 1
        self._last_counter, self._last_seq = counter, seq
        return self._latency(timestamp_ns, recv_ns)

    def _latency(self, timestamp_ns: int, recv_ns: int) -> float | None:
        lat = recv_ns - timestamp_ns
        if not 0 <= lat < MAX_PLAUSIBLE_LATENCY_NS:
            return None
        ms = lat / 1e6
        self.latency_ms.append(ms)
        return ms

    def summary(self) -> dict[str, Any]:
        expected = self.received + self.lost
        out: dict[str, Any] = {"received": self.received, "lost": self.lost,
                               "loss_percent": round(100.0 * self.lost / expected, 3) if expected else 0.0,
                               "late": self.late, "bad": self.bad, "skipped_frames": self.skipped_frames,
                               "restarts": self.restarts}
        if self.latency_ms:
            v = np.asarray(self.latency_ms)
            p50, p99 = np.percentile(v, [50, 99])
            out["latency_ms"] = {"p50": round(float(p50), 3), "p99": round(float(p99), 3),
                                 "max": round(float(v.max()), 3)}
        else:
            out["latency_ms"] = None
        return out

    def summary_line(self) -> str:
        s = self.summary()
        lat = s["latency_ms"]
        lat_s = (f"latency p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms, max {lat['max']:.2f} ms" if lat
                 else "latency n/a (no packets, or the sender's clock is not this host's)")
        return (f"received {s['received']}, lost {s['lost']} ({s['loss_percent']:.2f} %), late {s['late']}, "
                f"bad {s['bad']}, sender skipped {s['skipped_frames']} frames; {lat_s}")


def parse_datagram(data: bytes, fmt: str) -> tuple[int, dict[str, Any]]:
    """(packet counter, estimate JSON dict with ``timestamp_ns``) from one datagram; ValueError if invalid."""
    from glovedrv.sinks.protocol import MAGIC, PacketError, decode

    if fmt == "binary" or (fmt == "auto" and data[:4] == MAGIC):
        try:
            pkt = decode(data)
        except PacketError as e:
            raise ValueError(str(e)) from None
        d = pkt.to_estimate().to_json_dict()
        d["timestamp_ns"] = pkt.timestamp_ns
        if pkt.sender_latency_us is not None:
            d["sender_latency_us"] = pkt.sender_latency_us
        return pkt.counter, d
    try:
        d = json.loads(data)
    except (ValueError, UnicodeDecodeError) as e:
        raise ValueError(f"neither a glovedrv packet nor JSON ({e})") from None
    if not isinstance(d, dict) or "seq" not in d or "angles_deg" not in d:
        raise ValueError("JSON datagram is not an estimate (no seq / angles_deg)")
    _check_estimate_json(d)
    ts = d["timestamp_ns"] if "timestamp_ns" in d else round(float(d.get("t", 0)) * 1e9)
    d["timestamp_ns"] = int(ts)
    return int(d.get("packet", d["seq"])), d


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 1 << 64


def _check_estimate_json(d: dict[str, Any]) -> None:
    """Refuse (ValueError) a JSON datagram whose fields the consumer cannot use: anyone can send one."""
    if not _is_int(d["seq"]) or ("packet" in d and not _is_int(d["packet"])):
        raise ValueError("JSON estimate: seq / packet must be integers >= 0")
    if "timestamp_ns" in d and not _is_int(d["timestamp_ns"]):
        raise ValueError("JSON estimate: timestamp_ns must be an integer >= 0")
    t = d.get("t", 0)
    if "timestamp_ns" not in d and (isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 <= t < 1e10):
        raise ValueError("JSON estimate: t must be a number of seconds")
    if not isinstance(d.get("hand"), str) or not d["hand"]:
        raise ValueError("JSON estimate: hand must be a string")
    ang, fin = d["angles_deg"], d.get("fingers")
    for f in FINGERS:
        a = ang.get(f) if isinstance(ang, dict) else None
        st = fin.get(f) if isinstance(fin, dict) else None
        if not isinstance(a, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                              for v in a.values()):
            raise ValueError(f"JSON estimate: angles_deg.{f} must map joints to numbers")
        if not isinstance(st, dict) or "visible" not in st:
            raise ValueError(f"JSON estimate: fingers.{f} must be an object with visible")


def short_line(d: dict[str, Any], latency_ms: float | None) -> str:
    lat = f"{latency_ms:6.2f} ms" if latency_ms is not None else "   n/a   "
    parts = []
    for f in FINGERS:
        a = d["angles_deg"][f]
        st = d["fingers"][f]
        mark = "*" if st["visible"] else " "
        parts.append(f"{f[:2]}{mark}" + " ".join(f"{v:5.1f}" for v in a.values()))
    present = "" if d.get("hand_present", True) else " (no hand)"
    return f"{d['seq']:7d} {d['hand'][0].upper()} {lat} | " + " | ".join(parts) + present


def run(args: argparse.Namespace) -> int:
    if not 0 < args.port < 65536:
        raise UsageError(f"--port {args.port}: must be 1..65535")
    for name in ("count", "duration"):
        v = getattr(args, name)
        if v is not None and v <= 0:
            raise UsageError(f"--{name} must be > 0 (got {v})")
    try:
        infos = socket.getaddrinfo(args.host, args.port, type=socket.SOCK_DGRAM)
        sock = socket.socket(infos[0][0], socket.SOCK_DGRAM)
        sock.bind(infos[0][4])
    except OSError as e:
        raise UsageError(f"cannot listen on {args.host}:{args.port} ({e.strerror or e}); "
                         "is another listener running? pick --port") from None
    from glovedrv.sinks import is_loopback

    if not is_loopback(args.host):
        print(f"warning: listening on {args.host}, not loopback: anyone who can reach this machine can send "
              "datagrams to it (see SECURITY.md)", file=sys.stderr)
    rec: IO[str] | None = None
    if args.record:
        try:
            rec = open(args.record, "a", encoding="utf-8")  # noqa: SIM115 - closed in finally
        except OSError as e:
            sock.close()
            raise UsageError(f"--record {args.record}: cannot open ({e.strerror})") from None
    stats = StreamStats()
    start = time.monotonic()
    next_report = start + args.report_interval if args.report_interval > 0 else None
    sock.settimeout(0.2)
    print(f"listening on {args.host}:{args.port} ({args.format}); Ctrl-C to stop", file=sys.stderr)
    try:
        while True:
            if args.duration is not None and time.monotonic() - start >= args.duration:
                break
            if next_report is not None and time.monotonic() >= next_report:
                print(stats.summary_line(), file=sys.stderr)
                next_report += args.report_interval
            try:
                data = sock.recv(65536)
            except TimeoutError:
                continue
            recv_ns = time.monotonic_ns()
            try:
                counter, d = parse_datagram(data, args.format)
            except ValueError as e:
                stats.bad += 1
                if stats.bad <= 3:
                    log.warning("bad datagram (%d bytes): %s", len(data), e)
                continue
            lat = stats.add(counter, int(d["seq"]), int(d["timestamp_ns"]), recv_ns)
            if rec is not None:
                rec.write(json.dumps({**d, "recv_ns": recv_ns}, separators=(",", ":")) + "\n")
            if not args.quiet:
                print(json.dumps(d, separators=(",", ":")) if args.json else short_line(d, lat), flush=True)
            if args.count is not None and stats.received >= args.count:
                break
    except KeyboardInterrupt:
        pass
    finally:
        sock.close()
        if rec is not None:
            rec.close()
    print(stats.summary_line(), file=sys.stderr)
    return 0
