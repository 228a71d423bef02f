"""Coverage-guided fuzzing with atheris (optional: `pip install atheris`; not a test dependency).

    python tools/fuzz_atheris.py packet -atheris_runs=200000
    python tools/fuzz_atheris.py listen -atheris_runs=100000
    python tools/fuzz_atheris.py control -atheris_runs=100000
    python tools/fuzz_atheris.py motion -atheris_runs=50000
    python tools/fuzz_atheris.py profile -atheris_runs=20000
    python tools/fuzz_atheris.py tables -atheris_runs=5000

Each target feeds the bytes to one parser of outside input and lets only its documented
error through; anything else is a crash libFuzzer reports (with the input saved as
crash-*). Other arguments go to libFuzzer (-max_total_time=SECONDS, -max_len=N, ...).
"""

from __future__ import annotations

import atexit
import io
import json
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path

import atheris

with atheris.instrument_imports():
    import numpy as np
    import yaml

    from glovedrv.cli.cmd_listen import StreamStats, parse_datagram, short_line
    from glovedrv.daemon.control import ControlServer
    from glovedrv.errors import GlovedrvError, ProfileError, TableError
    from glovedrv.estimation.tables import load_tables
    from glovedrv.profile.io import HandProfile, validate
    from glovedrv.render.motion import motion_from_dict
    from glovedrv.sinks.protocol import PacketError, decode

_TMP = Path(tempfile.mkdtemp(prefix="glovedrv-atheris-"))
atexit.register(shutil.rmtree, _TMP, ignore_errors=True)


def packet(data: bytes) -> None:
    try:
        decode(data)
    except PacketError:
        pass


def listen(data: bytes) -> None:
    try:
        counter, d = parse_datagram(data, "auto")
    except ValueError:
        return
    StreamStats().add(counter, int(d["seq"]), int(d["timestamp_ns"]), 0)
    short_line(d, None)


_SERVER = ControlServer(_TMP / "unused.sock", lambda req: {"ok": False, "error": f"unknown {req['cmd']!r}"})


def control(data: bytes) -> None:
    for line in data.split(b"\n"):
        if line.strip():
            ans = _SERVER._answer(line)
            assert isinstance(ans, dict) and "ok" in ans
            json.dumps(ans)


def _yaml(data: bytes):
    try:
        return yaml.safe_load(data.decode("utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError, RecursionError):
        return None


def motion(data: bytes) -> None:
    doc = _yaml(data)
    try:
        motion_from_dict(doc, "fuzz.yaml")
    except ProfileError:
        pass


def profile(data: bytes) -> None:
    doc = _yaml(data)
    try:
        validate(HandProfile, doc, path="fuzz.yaml")
    except GlovedrvError:
        pass


def tables(data: bytes) -> None:
    """First half: tables.yaml text; second half: npz bytes (often a zip of the fuzz bytes as arrays)."""
    fdp = atheris.FuzzedDataProvider(data)
    meta = fdp.ConsumeUnicodeNoSurrogates(fdp.ConsumeIntInRange(0, 4000))
    raw = fdp.ConsumeBytes(fdp.remaining_bytes())
    d = _TMP / "set"
    d.mkdir(exist_ok=True)
    (d / "tables.yaml").write_text(meta)
    if raw[:2] != b"PK":  # help it past the zip layer: store the bytes as one .npy member
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            zf.writestr("total_flexion__values.npy", raw)
        raw = buf.getvalue()
    (d / "tables.npz").write_bytes(raw)
    try:
        load_tables(d)
    except TableError:
        pass


TARGETS = {f.__name__: f for f in (packet, listen, control, motion, profile, tables)}


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in TARGETS:
        raise SystemExit(f"usage: fuzz_atheris.py {{{','.join(TARGETS)}}} [libFuzzer options]")
    target = TARGETS[sys.argv.pop(1)]
    np.seterr(all="ignore")
    atheris.Setup(sys.argv, target)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
