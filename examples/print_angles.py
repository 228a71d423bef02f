#!/usr/bin/env python3
"""Print the joint angles glovedrv streams over UDP: the first consumer to copy.

Start the daemon, then this program (same machine):

    glovedrv run --source synthetic --sink udp://127.0.0.1:9301
    python examples/print_angles.py --port 9301

Each line shows the frame number, the hand and, per finger, its four joint angles
in degrees (thumb: cm_palmar cm_radial mp ip; other fingers: mp_flex mp_abd pip dip),
with ``*`` after fingers whose tip marker was seen. At the end (Ctrl-C, or after
``--count`` frames) it prints the stream's loss and latency.
"""

from __future__ import annotations

import argparse

from glovedrv.client import Receiver
from glovedrv.joints import FINGERS


def main() -> int:
    ap = argparse.ArgumentParser(description="Print glovedrv joint angles from the UDP stream.")
    ap.add_argument("--port", type=int, default=9301, help="UDP port glovedrv sends to (default 9301)")
    ap.add_argument("--count", type=int, default=0, help="stop after this many frames (default: run until Ctrl-C)")
    args = ap.parse_args()

    with Receiver("127.0.0.1", args.port) as rx:
        print(f"listening on 127.0.0.1:{rx.port}", flush=True)
        try:
            for n, d in enumerate(rx, start=1):  # one decoded datagram per frame
                if not d.hand_present:
                    print(f"{d.seq:6d} {d.hand:5s} hand lost", flush=True)
                else:
                    fingers = "  ".join(
                        f"{f}{'*' if d.fingers[f].visible else ' '} " + " ".join(f"{a:5.1f}" for a in d.angles_deg[i])
                        for i, f in enumerate(FINGERS))
                    print(f"{d.seq:6d} {d.hand:5s} {fingers}", flush=True)
                if n == args.count:
                    break
        except KeyboardInterrupt:
            pass
        print(rx.stats.summary_line(), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
