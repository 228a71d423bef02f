"""Atomic profile writes: real writer processes saving a big profile in a loop are killed with SIGKILL at
random moments; the file must always be the old or the new profile, whole and loadable.

The harness checks itself: the same kill schedule against a naive writer (open 'w' + write) must catch a torn
file, so a harness that could never see one would fail here instead of passing silently.
"""

from __future__ import annotations

import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from glovedrv.profile.io import dump_yaml, load_hand_profile, profile_to_dict
from glovedrv.profile.scale import anthropometric_profile
from glovedrv.profile.store import ProfileStore

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs POSIX SIGKILL")

WRITERS = 10  # parallel writer processes per batch, each on its own file
BIG_CHARS = 200_000  # a ~200 KB profile (long description): each write takes a while

WRITER = textwrap.dedent("""
    import sys
    from glovedrv.profile.io import atomic_write_text

    mode, target, a_path, b_path = sys.argv[1:5]
    texts = [open(a_path, encoding="utf-8").read(), open(b_path, encoding="utf-8").read()]

    def naive(path, text):  # what atomic_write_text exists to avoid
        with open(path, "w", encoding="utf-8") as fh:
            for i in range(0, len(text), 4096):
                fh.write(text[i:i + 4096])
                fh.flush()

    write = atomic_write_text if mode == "atomic" else naive
    i = 0
    while True:
        write(target, texts[i % 2])
        i += 1
        if i == 2:
            print("go", flush=True)
""")


def _texts(tmp_path: Path) -> tuple[Path, Path, str, str]:
    a = anthropometric_profile(180, 80, name="big", description="A" * BIG_CHARS)
    b = anthropometric_profile(200, 90, name="big", description="B" * BIG_CHARS)
    ta, tb = dump_yaml(profile_to_dict(a)), dump_yaml(profile_to_dict(b))
    pa, pb = tmp_path / "a.txt", tmp_path / "b.txt"
    pa.write_text(ta, encoding="utf-8")
    pb.write_text(tb, encoding="utf-8")
    return pa, pb, ta, tb


def _batch(tmp_path: Path, mode: str, seed: int) -> tuple[list[Path], int]:
    """Start WRITERS writers, kill each at a random moment; return the target files and leftover temp count."""
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    pa, pb, ta, _ = _texts(tmp_path)
    rng = random.Random(seed)
    targets, procs = [], []
    for k in range(WRITERS):
        d = tmp_path / f"{mode}{seed}_{k}" / "hands"
        d.mkdir(parents=True)
        t = d / "big.yaml"
        t.write_text(ta, encoding="utf-8")  # the "old" profile
        targets.append(t)
        procs.append(subprocess.Popen([sys.executable, str(script), mode, str(t), str(pa), str(pb)],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    try:
        for p in procs:
            line = p.stdout.readline()  # blocks until that writer has completed two saves
            assert line.strip() == "go", p.stderr.read()
        for p in procs:
            time.sleep(rng.uniform(0.0, 0.03))
            p.send_signal(signal.SIGKILL)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
            p.stdout.close()
            p.stderr.close()
    for p in procs:
        assert p.returncode == -signal.SIGKILL
    leftovers = sum(len(list(t.parent.glob(".*.tmp"))) for t in targets)
    return targets, leftovers


def test_killed_atomic_writer_leaves_old_or_new(tmp_path):
    _, _, ta, tb = _texts(tmp_path)
    targets, leftovers = _batch(tmp_path, "atomic", seed=1)
    seen = set()
    for t in targets:
        text = t.read_text(encoding="utf-8")
        assert text in (ta, tb), f"{t}: torn file ({len(text)} chars)"
        seen.add("A" if text == ta else "B")
        prof = load_hand_profile(t)
        assert prof.description[0] == ("A" if text == ta else "B")
        assert prof.anthropometry.hand_length_mm == (180.0 if text == ta else 200.0)
    # a killed writer may leave its temp file; the store ignores it and sweeps it once stale
    store = ProfileStore(root=targets[0].parent.parent)
    assert [e.name for e in store.entries("hand") if e.origin == "user"] == ["big"]
    print(f"{len(targets)} writers killed; final contents {sorted(seen)}; {leftovers} temp files left behind")


def test_harness_detects_a_naive_writer(tmp_path):
    _, _, ta, tb = _texts(tmp_path)
    for seed in range(3):  # each batch is ~10 kills; a torn file is near-certain in the first
        targets, _ = _batch(tmp_path, "naive", seed=seed)
        if any(t.read_text(encoding="utf-8") not in (ta, tb) for t in targets):
            return
    pytest.fail("30 kills of a non-atomic writer never tore a file: the kill harness cannot see tearing")
