"""``glovedrv cameras``: the cameras this machine has, for ``--source camera:INDEX`` (docs/daemon.md)."""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("cameras", help="list the cameras (index, name, resolutions) for --source camera:INDEX",
                       description="Opens each camera once and lists the resolutions its driver accepts. "
                                   "Exit status 1 when there is none.")
    p.set_defaults(func=run)


def format_camera(cam: Any) -> str:
    res = ", ".join(f"{w}x{h}" for w, h in cam.resolutions) or "no resolution reported"
    where = f" ({cam.path})" if cam.path else ""
    return f"camera:{cam.index}{where}  {cam.name or 'unnamed'}  [{res}]"


def run(args: argparse.Namespace) -> int:
    from glovedrv.capture.devices import list_cameras

    cams = list_cameras()
    if not cams:
        print("no cameras found (no video device opens: plug one in, or check `ls /dev/video*` and that you are "
              "in the 'video' group); `--source synthetic` plays the synthetic demo")
        return 1
    for cam in cams:
        print(format_camera(cam))
    return 0
