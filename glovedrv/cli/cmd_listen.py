"""``glovedrv listen``: the reference consumer of the UDP stream (docs/protocol.md).

A command around :class:`glovedrv.client.Receiver`: prints or records each
datagram and reports the stream's loss, reordering, sender skips, restarts and
latency (:class:`glovedrv.client.StreamStats`).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from typing import IO, Any

from glovedrv.client import DEFAULT_PORT, Datagram, Receiver
from glovedrv.errors import UsageError
from glovedrv.joints import FINGERS

log = logging.getLogger(__name__)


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


def short_line(d: Datagram, latency_ms: float | None) -> str:
    """One line per datagram: seq, hand, latency (this host, else the sender's), angles (* = tip visible)."""
    if latency_ms is not None:
        lat = f"{latency_ms:6.2f} ms"
    elif d.sender_latency_us is not None:
        lat = f"{d.sender_latency_us / 1000:6.2f} ms*"
    else:
        lat = "   n/a   "
    parts = []
    for i, f in enumerate(FINGERS):
        mark = "*" if d.fingers[f].visible else " "
        parts.append(f"{f[:2]}{mark}" + " ".join(f"{v:5.1f}" for v in d.angles_deg[i]))
    present = "" if d.hand_present else " (hand lost)"
    return f"{d.seq:7d} {d.hand[0].upper()} {lat} | " + " | ".join(parts) + present


def run(args: argparse.Namespace) -> int:
    if not 0 < args.port < 65536:
        raise UsageError(f"--port {args.port}: must be 1..65535")
    for name in ("count", "duration"):
        v = getattr(args, name)
        if v is not None and v <= 0:
            raise UsageError(f"--{name} must be > 0 (got {v})")
    rx = Receiver(args.host, args.port, fmt=args.format)
    try:
        rx.open()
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
            rx.close()
            raise UsageError(f"--record {args.record}: cannot open ({e.strerror})") from None
    stats = rx.stats
    start = time.monotonic()
    next_report = start + args.report_interval if args.report_interval > 0 else None
    from glovedrv.cli.listen_view import ListenView

    view = ListenView(sys.stdout) if not (args.json or args.quiet) else None
    if view is not None and not view.tty:  # piped: plain lines
        view.close()
        view = None
    try:
        print(f"listening on {args.host}:{rx.port} ({args.format}); Ctrl-C to stop", file=sys.stderr)
        while True:
            if args.duration is not None and time.monotonic() - start >= args.duration:
                break
            if next_report is not None and time.monotonic() >= next_report:
                if view is not None:  # above the table, which would otherwise be scrolled apart
                    view.block.write_above(stats.summary_line() + "\n", sys.stderr)
                else:
                    print(stats.summary_line(), file=sys.stderr)
                next_report += args.report_interval
            d = rx.recv(0.2)
            if d is None:
                continue
            lat = rx.last_latency_ms
            if rec is not None or args.json:
                js = d.to_json_dict()
                if rec is not None:
                    rec.write(json.dumps({**js, "recv_ns": rx.last_recv_ns}, separators=(",", ":")) + "\n")
            if view is not None:
                view.update(d, lat, stats.summary_line)
            elif not args.quiet:
                print(json.dumps(js, separators=(",", ":")) if args.json else short_line(d, lat), flush=True)
            if args.count is not None and stats.received >= args.count:
                break
    except KeyboardInterrupt:
        pass
    finally:
        rx.close()
        if view is not None:
            view.close()
        if rec is not None:
            rec.close()
    print(stats.summary_line(), file=sys.stderr)
    return 0
