"""``glovedrv plugins``: what is loaded, from where, and what each plugin registered (docs/plugins.md)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from glovedrv.errors import PluginError


def register(sub: Any) -> None:
    p = sub.add_parser("plugins", help="list loaded plugins, their origin and what they register",
                       description="Loads plugins exactly as `glovedrv run` does and lists them.")
    p.add_argument("--plugins-dir", metavar="DIR", help="also load loose *.py plugins from DIR")
    p.add_argument("--block-plugin", action="append", default=[], metavar="NAME",
                   help="do not load this plugin (repeatable; adds to GLOVEDRV_BLOCK_PLUGINS)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--hooks", action="store_true", help="also list the hooks each plugin implements")
    p.add_argument("--strict", action="store_true", help="exit 2 if any plugin failed to load or register")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from glovedrv.plugins import collect, get_plugin_manager, plugin_table

    pm = get_plugin_manager(plugins_dir=args.plugins_dir, blocked=args.block_plugin)
    registry = collect(pm)
    rows = plugin_table(pm, registry)
    failures = [{"plugin": f.name, "stage": f.stage, "error": f.error} for f in registry.failures]
    if args.json:
        print(json.dumps({"plugins": rows, "failures": failures}, indent=2))
    else:
        for r in rows:
            where = {"builtin": "built-in", "entrypoint": f"entry point {r['location']}",
                     "file": f"file {r['location']}"}.get(r["origin"], r["origin"])
            print(f"{r['name']}  ({where})")
            print(f"    registers: {', '.join(r['registers']) or 'nothing'}")
            if args.hooks:
                print(f"    hooks: {', '.join(r['hooks'])}")
        for f in failures:
            print(f"FAILED {f['plugin']}: {f['stage']}: {f['error']}")
        kinds = {"sources": registry.sources, "sinks": registry.sinks, "extractors": registry.extractors,
                 "strategies": registry.strategies}
        print("available: " + "; ".join(f"{k} {', '.join(sorted(v)) or '-'}" for k, v in kinds.items()))
    if args.strict and failures:
        raise PluginError(f"{len(failures)} plugin failure(s): " +
                          "; ".join(f"{f['plugin']} ({f['stage']}): {f['error']}" for f in failures))
    return 0
