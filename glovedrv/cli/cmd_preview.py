"""``glovedrv preview [PORT]``: the camera and the pipeline with the live view, no sinks (docs/preview.md)."""

from __future__ import annotations

import argparse
from typing import Any

from glovedrv.cli import cmd_run


def register(sub: Any) -> None:
    p = sub.add_parser(
        "preview", help="see what the camera sees: the live view in the browser, nothing streamed",
        description="Run the camera and the estimation pipeline without sinks and serve the live view at "
                    f"http://127.0.0.1:PORT/ (default {cmd_run.DEFAULT_PREVIEW_PORT}): the image with overlays, "
                    "the 3D hand, the joint angles, fps and latency. Stop with Ctrl-C. Takes the options of "
                    "`glovedrv run` but --sink. Reference: docs/preview.md.",
    )
    p.add_argument("port", nargs="?", type=cmd_run.preview_port, default=cmd_run.DEFAULT_PREVIEW_PORT,
                   metavar="PORT", help=f"port on 127.0.0.1 (default {cmd_run.DEFAULT_PREVIEW_PORT}; 0 = any free one)")
    cmd_run.add_arguments(p, sinks=False)
    p.set_defaults(func=run, instance="glovedrv-preview")


def run(args: argparse.Namespace) -> int:
    args.sink = ["none"]
    args.preview = args.port
    return cmd_run.run(args)
