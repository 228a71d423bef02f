"""``glovedrv status``: ask a running daemon over its control socket (docs/daemon.md).

Also sends the control commands: ``--reload``, ``--switch-profile P`` / ``--switch-camera C``, ``--stop``.
Exit status 1 when no daemon answers.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("status", help="show a running daemon's rates, timings and sinks; reload/switch/stop it",
                       description="Talks to `glovedrv run` over its Unix control socket.")
    p.add_argument("--instance", default="glovedrv", help="the daemon's --instance name (default glovedrv)")
    p.add_argument("--json", action="store_true", help="print the raw status JSON")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--reload", action="store_true", help="re-read the profiles (like SIGHUP); re-enables sinks")
    g.add_argument("--stop", action="store_true", help="stop the daemon cleanly")
    p.add_argument("--switch-profile", metavar="P", help="switch to hand profile P")
    p.add_argument("--switch-camera", metavar="C", help="switch to camera profile C (reopens the source)")
    p.set_defaults(func=run)


def _ms(s: dict[str, Any] | None) -> str:
    return f"p50 {s['p50']:.2f} / p99 {s['p99']:.2f} ms" if s else "-"


def format_status(st: dict[str, Any]) -> str:
    src, pipe = st["source"], st["pipeline"]
    lines = [
        f"glovedrv {st['version']} pid {st['pid']}, up {st['uptime_s']:.0f} s, "
        f"profile {st['profile']}, camera {st['camera']}, reloads {st['reloads']}",
        f"source   {src['name']} [{src.get('state', '?')}]: {src.get('fps', 0):.1f} fps, {src.get('frames', 0)} frames,"
        f" {src.get('dropped', 0)} dropped, {src.get('errors', 0)} errors",
        f"pipeline {pipe['fps']:.1f} fps, {pipe['estimates']} estimates, {pipe['errors']} errors; "
        f"process {_ms(pipe['ms'])}; hand-off wait {_ms(pipe['wait_ms'])}",
    ]
    for k, v in pipe.get("stages_ms", {}).items():
        lines.append(f"  stage {k:<16} {_ms(v)}")
    for b in st.get("model_builds", []):
        lines.append(f"model    posture model for {b['profile']}: building, {b['percent']:.0f} % "
                     f"({b['done']} of {b['total']} postures, {b['elapsed_s']:.0f} s); hidden fingers use the "
                     "tables' estimate until it is ready")
    if st.get("log"):
        lines.append(f"log      {st['log']}")
    for s in st["sinks"]:
        err = f"; last error: {s['last_error']}" if s["last_error"] else ""
        lines.append(f"sink     {s['name']} [{s['state']}]: {s['sent']} sent, {s['dropped']} dropped, "
                     f"{s['skipped']} skipped, {s['failures']} failures; latency {_ms(s['latency_ms'])}{err}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from glovedrv.daemon.control import ControlUnavailable, request, socket_path

    path = socket_path(args.instance)
    if args.switch_profile or args.switch_camera:
        req: dict[str, Any] = {"cmd": "switch", "profile": args.switch_profile, "camera": args.switch_camera}
    elif args.reload:
        req = {"cmd": "reload"}
    elif args.stop:
        req = {"cmd": "stop"}
    else:
        req = {"cmd": "status"}
    try:
        ans = request(req, path=path)
    except ControlUnavailable as e:
        from glovedrv.logs import describe_default

        print(f"glovedrv status: {e}; the daemon's log: {describe_default(args.instance)}", file=sys.stderr)
        return 1
    if not ans.get("ok"):
        print(f"glovedrv status: {req['cmd']} failed: {ans.get('error', 'unknown error')}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(ans.get("status", ans), indent=2))
    elif req["cmd"] == "status":
        print(format_status(ans["status"]))
    else:
        extra = {k: v for k, v in ans.items() if k != "ok"}
        print(f"{req['cmd']}: ok" + (f" ({', '.join(f'{k} {v}' for k, v in extra.items())})" if extra else ""))
    return 0
