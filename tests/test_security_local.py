"""Security on this machine: the control socket is the user's only, YAML is safe-loaded, no shell,
plugins only from where the user said, profile names stay in the store."""

from __future__ import annotations

import ast
import functools
import os
import shutil
import socket
import stat
import threading
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from test_daemon_doubles import PipelineDouble, SourceDouble

from glovedrv.daemon import Daemon, DaemonConfig, request
from glovedrv.errors import ProfileError
from glovedrv.plugins import get_plugin_manager
from glovedrv.profile.store import ProfileStore, check_name

PKG = Path(__file__).resolve().parents[1] / "glovedrv"
NOBODY = 65534


@functools.cache
def _sources() -> list[tuple[Path, ast.AST]]:
    return [(p, ast.parse(p.read_text(), str(p))) for p in sorted(PKG.rglob("*.py"))]


def _calls(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            owner = f.value.id if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) else ""
            yield node, owner, name


# ------------------------------------------------------------------ the control socket

class Serving:
    def __init__(self, path: Path) -> None:
        self.d = Daemon(SourceDouble(n=None, fps=50), PipelineDouble(), [],
                        config=DaemonConfig(control_path=path, stats_interval_s=0))
        self.path = path
        self.t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        with self.d:
            self.d.run()

    def __enter__(self) -> Serving:
        self.t.start()
        end = time.monotonic() + 5
        while not self.path.exists() and time.monotonic() < end:
            time.sleep(0.01)
        return self

    def __exit__(self, *exc) -> None:
        self.d.stop("test end")
        self.t.join(5)


def _connect_as(uid: int, path: Path) -> str:
    """Fork a child that drops to ``uid`` and asks for status; returns what it saw."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: no Python-level cleanup, only socket calls, then _exit
        try:
            os.close(r)
            os.setgroups([])
            os.setgid(uid)
            os.setuid(uid)
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.settimeout(5)
            try:
                s.connect(str(path))
                s.sendall(b'{"cmd": "status"}\n')
                data = s.recv(65536)
                msg = "answer:" + data.decode(errors="replace")[:200] if data else "closed"
            except OSError as e:
                msg = f"error:{type(e).__name__}"
            os.write(w, msg.encode())
        finally:
            os._exit(0)
    os.close(w)
    os.waitpid(pid, 0)
    with os.fdopen(r) as fh:
        return fh.read()


@pytest.fixture
def runtime_in_tmp():
    """A runtime dir directly in /tmp (pytest's tmp_path sits in a 0700 root dir nobody could traverse)."""
    rt = Path("/tmp") / f"glovedrv-sec-{os.getpid()}-{time.monotonic_ns()}"
    yield rt
    shutil.rmtree(rt, ignore_errors=True)


needs_root = pytest.mark.skipif(not hasattr(os, "getuid") or os.getuid() != 0,
                                reason="switching to another uid needs root (run as root to test SO_PEERCRED)")


@needs_root
def test_another_user_cannot_reach_the_socket_through_its_0700_directory(runtime_in_tmp):
    rt = runtime_in_tmp
    path = rt / "glovedrv.sock"
    with Serving(path):
        assert stat.S_IMODE(rt.stat().st_mode) == 0o700 and stat.S_IMODE(path.stat().st_mode) == 0o600
        got = _connect_as(NOBODY, path)
        assert got == "error:PermissionError", got
        assert request({"cmd": "status"}, path=path)["ok"]  # the owner still can


@needs_root
def test_another_uid_is_refused_by_peer_credentials_even_when_the_modes_are_opened(runtime_in_tmp, caplog):
    rt = runtime_in_tmp
    path = rt / "glovedrv.sock"
    with Serving(path):
        os.chmod(rt, 0o755)  # a careless chmod: the socket's own check must still refuse
        os.chmod(path, 0o777)
        got = _connect_as(NOBODY, path)
        assert got in ("closed", "error:ConnectionResetError", "error:BrokenPipeError"), got  # no status leaked
        end = time.monotonic() + 2
        while f"refused a connection from uid {NOBODY}" not in caplog.text and time.monotonic() < end:
            time.sleep(0.02)
        assert f"refused a connection from uid {NOBODY}" in caplog.text
        ans = request({"cmd": "status"}, path=path)
        assert ans["ok"] and ans["status"]["running"]


def test_the_runtime_directory_of_another_user_is_refused(tmp_path):
    """A pre-created runtime dir owned by someone else (a /tmp squatter) is not used."""
    from glovedrv.daemon.control import ControlServer
    from glovedrv.errors import UsageError

    d = tmp_path / "squat"
    d.mkdir()
    if os.getuid() == 0:
        os.chown(d, NOBODY, NOBODY)
    else:
        pytest.skip("needs root to create a directory owned by another uid")
    with pytest.raises(UsageError, match="belongs to uid"):
        ControlServer(d / "x.sock", lambda req: {}).start()


# ------------------------------------------------------------------ code-level rules (AST, not grep)

def test_yaml_is_only_ever_safe_loaded():
    bad = []
    for p, tree in _sources():
        for node, owner, name in _calls(tree):
            if owner == "yaml" and name in ("load", "load_all", "full_load", "full_load_all", "unsafe_load",
                                            "unsafe_load_all"):
                bad.append(f"{p}:{node.lineno} yaml.{name}")
            if any(isinstance(k.value, ast.Attribute) and k.value.attr in ("Loader", "FullLoader", "UnsafeLoader")
                   for k in node.keywords):
                bad.append(f"{p}:{node.lineno} unsafe Loader=")
    assert not bad, bad
    # every file is read through glovedrv.profile.io.safe_load (yaml.safe_load, or the same safe constructor on
    # libyaml's parser), whose loader constructs plain data only
    from glovedrv.profile.io import SAFE_LOADER

    assert issubclass(SAFE_LOADER, yaml.constructor.SafeConstructor)
    assert not issubclass(SAFE_LOADER, yaml.constructor.FullConstructor)
    assert sum(1 for _p, t in _sources() for _n, o, n in _calls(t) if o == "yaml" and n == "safe_load") >= 1
    assert sum(1 for _p, t in _sources() for _n, _o, n in _calls(t) if n == "safe_load") >= 3


def test_no_shell_eval_or_pickle_on_input():
    bad = []
    for p, tree in _sources():
        for node, owner, name in _calls(tree):
            where = f"{p.relative_to(PKG.parent)}:{node.lineno}"
            if (owner, name) in (("os", "system"), ("os", "popen"), ("pickle", "load"), ("pickle", "loads"),
                                 ("marshal", "loads"), ("os", "execl"), ("os", "execvp")) or \
                    (owner == "" and name in ("eval", "exec")):
                bad.append(f"{where} {owner}.{name}")
            for k in node.keywords:
                if k.arg == "shell" and not (isinstance(k.value, ast.Constant) and k.value.value is False):
                    bad.append(f"{where} shell=")
                if k.arg == "allow_pickle" and not (isinstance(k.value, ast.Constant) and k.value.value is False):
                    bad.append(f"{where} allow_pickle=")
            if owner == "subprocess" and node.args and not isinstance(node.args[0], (ast.List, ast.Tuple, ast.Name)):
                bad.append(f"{where} subprocess.{name} with a non-list command")
    assert not bad, bad


def test_numpy_loads_refuse_pickles():
    loads = [(p, n) for p, t in _sources() for n, o, name in _calls(t) if o == "np" and name == "load"]
    assert loads
    for p, n in loads:
        kw = {k.arg: k.value for k in n.keywords}
        assert "allow_pickle" in kw and kw["allow_pickle"].value is False, f"{p}:{n.lineno}"


# ------------------------------------------------------------------ plugins only from where the user said

def test_plugins_come_only_from_builtins_entry_points_and_the_named_dir(tmp_path, monkeypatch):
    evil = "import pathlib; pathlib.Path(%r).write_text('ran')\n"
    marker = tmp_path / "ran"
    for d in (tmp_path / "cwd", Path(os.environ["GLOVEDRV_HOME"]) / "plugins", Path(os.environ["GLOVEDRV_HOME"])):
        d.mkdir(parents=True, exist_ok=True)
        (d / "glovedrv_evil.py").write_text(evil % str(marker))
        (d / "evil.py").write_text(evil % str(marker))
    monkeypatch.chdir(tmp_path / "cwd")
    monkeypatch.delenv("GLOVEDRV_PLUGINS_DIR", raising=False)
    pm = get_plugin_manager()
    assert not marker.exists()
    assert {o.kind for o in pm.origins.values()} <= {"builtin", "entrypoint"}, pm.origins
    named = tmp_path / "named"
    named.mkdir()
    (named / "mine.py").write_text("X = 1\n")
    pm = get_plugin_manager(plugins_dir=named)
    assert pm.origins["mine"].kind == "file" and not marker.exists()
    import sys

    assert "mine" not in sys.modules  # a loose plugin cannot shadow a top-level module


# ------------------------------------------------------------------ profile names stay in the store

@settings(max_examples=300, deadline=None)
@given(st.text(max_size=80) | st.sampled_from(["..", "../x", "a/../../b", "/etc/passwd", "~root", ".hidden",
                                              "a\0b", "x" * 65, "ok.name-1", "C:\\x", "a\\..\\b"]))
def test_any_accepted_name_maps_inside_the_store(name):
    store = ProfileStore(root="/store")
    try:
        check_name(name)
    except ProfileError:
        return
    for kind in ("hand", "camera"):
        p = store.user_path(name, kind)
        assert os.path.normpath(p).startswith("/store/") and p.parent.name in ("hands", "cameras")
        assert p.name == f"{name}.yaml" and "/" not in name and "\\" not in name and ".." not in name
    assert os.path.normpath(store.table_dir(name)).startswith("/store/tables/")


def test_hostile_names_are_refused_everywhere(tmp_path, capsys):
    from glovedrv.cli.main import main
    from glovedrv.profile.io import load_hand_profile

    for bad in ("../../etc/passwd", "..", ".x", "a/b"):
        assert main(["profile", "use", bad]) == 2
        assert main(["profile", "delete", bad]) == 2
        with pytest.raises(ProfileError):
            ProfileStore().table_dir(bad)
    with pytest.raises(ProfileError):  # with a '/', it is a path the user gave: read, and refused as no profile
        load_hand_profile("../../etc/passwd")
    err = capsys.readouterr().err
    assert "invalid profile name" in err


def test_a_symlinked_runtime_directory_is_refused(tmp_path):
    """A planted /tmp/glovedrv-<uid> symlink would make the daemon chmod 0700 whatever it points at."""
    from glovedrv.daemon.control import ControlServer
    from glovedrv.errors import UsageError

    victim = tmp_path / "public"
    victim.mkdir(mode=0o755)
    (tmp_path / "link").symlink_to(victim)
    with pytest.raises(UsageError, match="symbolic link"):
        ControlServer(tmp_path / "link" / "x.sock", lambda req: {}).start()
    assert stat.S_IMODE(victim.stat().st_mode) == 0o755


def test_listen_on_a_non_loopback_address_warns(capsys):
    from glovedrv.cli.main import main

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("0.0.0.0", 0))
    port = s.getsockname()[1]
    s.close()
    assert main(["listen", "--host", "0.0.0.0", "--port", str(port), "--duration", "0.1", "--quiet"]) == 0
    assert "not loopback" in capsys.readouterr().err
