"""Fault suite, files: hostile profiles and table sets, reloads that must keep the old profile,
and kill -9 during a table-set save.

What must hold: every hostile file is refused with the domain error (ProfileError /
TableError) naming the file, quickly, without a traceback; a reload (SIGHUP or the
control channel) with a broken profile keeps the profile in use; a save killed at any
moment leaves a table set that loads whole (old or new) or is refused whole.
"""

from __future__ import annotations

import io
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from test_daemon_doubles import UdpCollector
from test_estimation_tables import make_set
from test_reliability_signals import DaemonLog

from glovedrv.daemon import request
from glovedrv.errors import ProfileError, TableError
from glovedrv.estimation import tables as tmod
from glovedrv.estimation.tables import load_tables, save_tables
from glovedrv.profile.io import builtin_profiles_dir, load_hand_profile

GOOD = (builtin_profiles_dir() / "default_right.yaml").read_text()

BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi", strict=True)) + \
    "name: *i\n"


def _hostile_profiles(tmp_path: Path) -> dict[str, Path]:
    out = {}

    def put(name: str, data: str | bytes) -> None:
        p = tmp_path / f"{name}.yaml"
        p.write_bytes(data if isinstance(data, bytes) else data.encode())
        out[name] = p

    put("truncated", GOOD[: len(GOOD) // 2])
    put("truncated_mid_token", GOOD[: GOOD.index("lengths_mm") + 4])
    put("corrupted", bytes(random.Random(1).randrange(256) for _ in range(3000)))
    put("empty", "")
    put("nul_bytes", GOOD.replace("\n", "\0\n", 5))
    put("wrong_version", GOOD.replace("schema_version: 1", "schema_version: 99"))
    put("nan", GOOD.replace("{proximal: 45.81,", "{proximal: .nan,"))
    put("inf", GOOD.replace("{proximal: 45.81,", "{proximal: -.inf,"))
    put("python_tag", "!!python/object/apply:os.system ['touch /tmp/glovedrv-pwned']\n")
    put("python_tag_nested", GOOD.replace("name: default_right", "name: !!python/object/apply:os.getcwd []"))
    put("list_top", "- 1\n- 2\n")
    put("alias_bomb", BOMB)
    put("huge", "description: '" + "x" * (5 * 1024 * 1024) + "'\n")
    put("deep_nesting", "a: " + "[" * 5000 + "]" * 5000 + "\n")
    put("wrong_types", GOOD.replace("{proximal: 45.81,", "{proximal: [1, 2],"))
    return out


def test_hostile_hand_profiles_are_refused_with_a_profile_error(tmp_path):
    for name, path in _hostile_profiles(tmp_path).items():
        t0 = time.thread_time()  # CPU time of this thread: what the refusal costs, whatever else loads the machine
        with pytest.raises(ProfileError) as e:
            load_hand_profile(path)
        took = time.thread_time() - t0
        msg = str(e.value)
        assert str(path) in msg and "\n" not in msg, (name, msg)
        assert took < 2.0, f"{name}: took {took:.1f} s of CPU to refuse"
    assert not Path("/tmp/glovedrv-pwned").exists()


def test_a_symlink_in_the_store_pointing_outside_is_refused(tmp_path):
    """A store entry that is a link out of the store (e.g. planted by another tool) is not followed."""
    from glovedrv.profile.io import user_store_dir

    outside = tmp_path / "outside.yaml"
    outside.write_text(GOOD.replace("name: default_right", "name: evil"))
    hands = user_store_dir() / "hands"
    hands.mkdir(parents=True)
    (hands / "evil.yaml").symlink_to(outside)
    with pytest.raises(ProfileError, match="symbolic link"):
        load_hand_profile("evil")


# ------------------------------------------------------------------ table sets

def _npz_with_header(arrays: dict[str, np.ndarray], liar: str, shape: tuple[int, ...]) -> bytes:
    """An .npz whose member ``liar`` claims ``shape`` in its .npy header but holds 16 bytes."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for k, a in arrays.items():
            b = io.BytesIO()
            if k == liar:
                np.lib.format.write_array_header_1_0(b, {"descr": "<f8", "fortran_order": False, "shape": shape})
                b.write(b"\0" * 16)
            else:
                np.save(b, a)
            zf.writestr(f"{k}.npy", b.getvalue())
    return buf.getvalue()


def _hostile_table_sets(tmp_path: Path, hand) -> dict[str, Path]:
    base = save_tables(make_set(hand), tmp_path / "base")
    meta = yaml.safe_load((base / "tables.yaml").read_text())
    base_npz = tmod.arrays_path(base)
    meta.pop("arrays_file")  # the hostile copies below keep their arrays in the legacy tables.npz
    with np.load(base_npz) as z:
        arrays = {k: z[k] for k in z.files}
    out = {}

    def make(name: str, *, npz: bytes | None = None, meta_text: str | None = None, nohash: bool = True) -> None:
        d = tmp_path / name
        d.mkdir()
        m = dict(meta)
        if nohash:
            m["arrays_sha256"] = None
        (d / "tables.yaml").write_text(meta_text if meta_text is not None else yaml.safe_dump(m))
        (d / "tables.npz").write_bytes(npz if npz is not None else base_npz.read_bytes())
        out[name] = d

    def npz_of(mut) -> bytes:
        a = {k: v.copy() for k, v in arrays.items()}
        mut(a)
        b = io.BytesIO()
        np.savez(b, **a)
        return b.getvalue()

    full = base_npz.read_bytes()
    make("truncated_npz", npz=full[: len(full) // 2])
    make("corrupted_npz", npz=bytes(random.Random(2).randrange(256) for _ in range(len(full))))
    make("torn_write", npz=npz_of(lambda a: None), nohash=False)  # new arrays, old hash
    make("claims_huge_array", npz=_npz_with_header(arrays, "total_flexion__values", (10 ** 12,)))
    make("claims_big_array", npz=_npz_with_header(arrays, "total_flexion__values", (300, 1000, 1000)))
    make("nan", npz=npz_of(lambda a: a["thumb_total__values"].__setitem__((0, 0, 0), np.nan)))
    make("wrong_shape", npz=npz_of(lambda a: a.__setitem__("thumb_total__values", np.zeros((2, 2)))))
    make("object_array", npz=npz_of(lambda a: a.__setitem__("thumb_total__counts", np.array([{}, 1], object))))
    make("complex", npz=npz_of(lambda a: a.__setitem__("thumb_total__keys",
                                                         a["thumb_total__keys"].astype(complex))))
    make("wrong_version", meta_text=yaml.safe_dump({**meta, "format_version": 7}))
    make("python_tag", meta_text="!!python/object/apply:os.system ['touch /tmp/glovedrv-pwned']\n")
    make("alias_bomb", meta_text=BOMB)
    make("truncated_yaml", meta_text=yaml.safe_dump(meta)[:200])
    make("huge_yaml", meta_text="name: '" + "x" * (2 * 1024 * 1024) + "'\n")
    make("too_many_tables", meta_text=yaml.safe_dump(
        {**meta, "kinds": {**meta["kinds"], "thumb_total": {**meta["kinds"]["thumb_total"],
                                                             "key_shape": [10 ** 9], "tables": 10 ** 9}}}))
    return out


def test_hostile_table_sets_are_refused_whole_with_a_table_error(tmp_path, hand):
    for name, d in _hostile_table_sets(tmp_path, hand).items():
        t0 = time.thread_time()  # CPU time, not wall-clock time (a loaded machine only stretches the latter)
        try:
            load_tables(d)
        except TableError as e:
            msg = str(e)
        else:
            raise AssertionError(f"{name}: a hostile table set was loaded")
        took = time.thread_time() - t0
        assert str(d) in msg, (name, msg)
        assert took < 3.0, f"{name}: took {took:.1f} s of CPU to refuse"
    assert not Path("/tmp/glovedrv-pwned").exists()


KILLS = 8
TABLE_WRITER = textwrap.dedent("""
    import pickle, sys
    from glovedrv.estimation.tables import save_tables
    target, a, b = sys.argv[1:4]
    sets = [pickle.load(open(a, "rb")), pickle.load(open(b, "rb"))]
    i = 0
    while True:
        save_tables(sets[i % 2], target)
        i += 1
        if i == 2:
            print("go", flush=True)
""")


def test_kill_9_during_a_table_set_save_never_leaves_a_partial_set(tmp_path, hand):
    """The arrays go to a new hash-named file and the metadata's atomic rename is the commit point,
    so a save killed at any moment leaves the old set or the new one, whole and loadable."""
    import pickle

    a = make_set(hand)
    sb = {k: tmod.make_stack(s.kind, s.key_axes, s.key_grid, s.area, s.perimeter, s.values + 1.0, s.counts)
          for k, s in a.stacks.items()}
    b = tmod.TableSet(a.meta, sb)
    pa, pb = tmp_path / "a.pkl", tmp_path / "b.pkl"
    pa.write_bytes(pickle.dumps(a))
    pb.write_bytes(pickle.dumps(b))
    script = tmp_path / "w.py"
    script.write_text(TABLE_WRITER)
    rng = random.Random(8)
    outcomes = {"old_or_new": 0, "refused": 0}
    for k in range(KILLS):
        target = tmp_path / f"set{k}"
        save_tables(a, target)
        p = subprocess.Popen([sys.executable, str(script), str(target), str(pa), str(pb)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        try:
            assert p.stdout.readline().strip() == "go", p.stderr.read()
            time.sleep(rng.uniform(0, 0.05))
            p.send_signal(signal.SIGKILL)
        finally:
            p.wait(10)
            p.stdout.close()
            p.stderr.close()
        try:
            got = load_tables(target)
        except TableError as e:
            assert "arrays_sha256" in str(e), e
            outcomes["refused"] += 1
            continue
        def eq(x, y):  # values are stored as float32; the two saves differ by 1.0
            return bool(np.allclose(x, y, rtol=0, atol=1e-3))

        same = [all(eq(got.stacks[k].values, src[k].values) for k in src) for src in (a.stacks, sb)]
        detail = {k: [eq(got.stacks[k].values, src[k].values) for src in (a.stacks, sb)] for k in sb}
        assert any(same), f"a table set mixing two saves was loaded: {detail}"
        outcomes["old_or_new"] += 1
    print("kill -9 during save_tables:", outcomes)
    assert outcomes == {"old_or_new": KILLS, "refused": 0}


# ------------------------------------------------------------------ reload keeps the old profile

KEPT = "failed, keeping the current profile"


def test_sighup_and_control_reload_with_a_broken_profile_keep_the_old_one(tmp_path):
    prof = tmp_path / "mine.yaml"
    prof.write_text(GOOD.replace("name: default_right", "name: mine"))
    rt = tmp_path / "rt"
    env = {**os.environ, "GLOVEDRV_RUNTIME_DIR": str(rt), "GLOVEDRV_HOME": str(tmp_path / "home")}
    with UdpCollector() as col:
        proc = subprocess.Popen(
            [sys.executable, "-m", "glovedrv", "run", "--source", "synthetic", "--profile", str(prof),
             "--pipeline", "truth",
             "--stats-interval", "0", "--sink", f"udp://127.0.0.1:{col.port}"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        log = DaemonLog(proc, (KEPT,))
        sock = rt / "glovedrv.sock"
        try:
            assert col.wait_for(5, timeout_s=120), "daemon did not start streaming"
            prof.write_text(GOOD[:300])  # truncated by an editor crash
            proc.send_signal(signal.SIGHUP)
            assert log.events[KEPT].wait(120), log.text()[-2000:]  # the SIGHUP reload was refused
            prof.write_text("!!python/object/apply:os.system ['touch /tmp/glovedrv-pwned']\n")
            ans = request({"cmd": "reload"}, path=sock, timeout_s=60)
            assert ans["ok"] is False and str(prof) in ans["error"]
            ans = request({"cmd": "switch", "profile": "../../etc/passwd"}, path=sock, timeout_s=60)
            assert ans["ok"] is False
            st = request({"cmd": "status"}, path=sock, timeout_s=60)["status"]
            assert st["profile"] == "mine" and st["running"] and st["reloads"] == 0
            assert col.wait_for(len(col.packets) + 5, timeout_s=60)  # still streaming
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        err = log.text()
    assert proc.returncode == 0, err
    assert err.count(KEPT) >= 2, err
    assert "Traceback" not in err
    assert not Path("/tmp/glovedrv-pwned").exists()
