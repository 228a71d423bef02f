"""``python -m glovedrv.sinks.hid``: print the descriptor, or decode a stream of glove reports as JSON lines.

    python -m glovedrv.sinks.hid --descriptor > glove.rdesc     # binary descriptor (for hid-decode)
    python -m glovedrv.sinks.hid /dev/hidraw3                    # live, from the uhid device
    python -m glovedrv.sinks.hid /tmp/glove.fifo                 # from a hid:file: FIFO or recording
    python -m glovedrv.sinks.hid --prefix u16 /tmp/glove.bin     # a recording written with ?prefix=u16

Exit status 0 at end of input, 2 for an unreadable path or a malformed stream.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
from collections.abc import Iterator, Sequence
from typing import BinaryIO

from glovedrv.sinks.hid.descriptor import GLOVE_DESCRIPTOR, REPORT_ID, REPORT_SIZE
from glovedrv.sinks.hid.report import decode_report


def iter_reports(f: BinaryIO, prefix: str = "none") -> Iterator[bytes]:
    """Yield each report of a stream: bare 64-byte reports, ``u16``-prefixed ones, or hidraw reads."""
    while True:
        if prefix == "u16":
            head = f.read(2)
            if len(head) < 2:
                return
            (n,) = struct.unpack("<H", head)
        else:
            n = REPORT_SIZE
        data = f.read(n)
        if not data:
            return
        if len(data) != n:
            raise ValueError(f"truncated report ({len(data)} of {n} bytes)")
        yield data


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m glovedrv.sinks.hid", description=__doc__.splitlines()[0])
    p.add_argument("path", nargs="?", help="hidraw node, FIFO or recording to decode")
    p.add_argument("--descriptor", action="store_true", help="write the binary report descriptor to stdout")
    p.add_argument("--prefix", choices=("none", "u16"), default="none", help="framing of a recording")
    args = p.parse_args(argv)
    if args.descriptor:
        sys.stdout.buffer.write(GLOVE_DESCRIPTOR)
        return 0
    if not args.path:
        p.error("give a PATH to decode, or --descriptor")
    try:
        with open(args.path, "rb", buffering=0) as f:
            for data in iter_reports(f, args.prefix):
                if data[0] != REPORT_ID:
                    continue  # another report of a composite device
                sys.stdout.write(json.dumps(decode_report(data).to_dict(), separators=(",", ":")) + "\n")
                sys.stdout.flush()
    except OSError as e:
        sys.stderr.write(f"{args.path}: cannot read ({e.strerror})\n")
        return 2
    except ValueError as e:
        sys.stderr.write(f"{args.path}: {e}\n")
        return 2
    except KeyboardInterrupt:
        return 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
