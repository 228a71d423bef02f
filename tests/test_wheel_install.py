"""glovedrv as a user gets it: a wheel installed into a fresh virtual environment, used from an empty folder.

The wheel is built from a copy of the package sources (so nothing left over in the source tree can
slip into it), installed with its dependencies into a new venv without the system site-packages,
and every command is run from an empty temporary folder with a fresh ``HOME`` and no
``GLOVEDRV_HOME``: a command that reads a file relative to the source tree fails here.

The posture model is a cache derived from a profile (``$XDG_CACHE_HOME/glovedrv/posture``, tens of
seconds to build); the commands share the suite's cache so the test stays near a minute.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import tomllib
import venv
from pathlib import Path

import numpy as np
import pytest

from glovedrv.sinks.protocol import decode
from glovedrv.temporal.posture_model import default_cache_dir, posture_model_for

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
VERSION = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["version"]
PIP_S = 600  # a fresh install may download the dependencies
COMMAND_S = 120


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The ``bin`` folder of a fresh venv with the glovedrv wheel installed (dependencies included)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(ROOT / "glovedrv", src / "glovedrv", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    dist = tmp / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(src)],
                   check=True, timeout=PIP_S)
    wheels = list(dist.glob("glovedrv-*.whl"))
    assert [w.name for w in wheels] == [f"glovedrv-{VERSION}-py3-none-any.whl"]
    env_dir = tmp / "venv"
    venv.EnvBuilder(with_pip=True, system_site_packages=False).create(env_dir)
    bindir = env_dir / "bin"
    subprocess.run([str(bindir / "python"), "-m", "pip", "install", "-q", "--no-compile", str(wheels[0])],
                   check=True, timeout=PIP_S)
    return bindir


@pytest.fixture(scope="module")
def user_env(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """An empty working folder and the environment of a new user (fresh HOME, no glovedrv variables)."""
    tmp = tmp_path_factory.mktemp("user")
    (tmp / "home").mkdir()
    (tmp / "work").mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("GLOVEDRV_", "XDG_", "PYTHON", "VIRTUAL_ENV"))}
    env["HOME"] = str(tmp / "home")
    env["XDG_CACHE_HOME"] = str(default_cache_dir().parents[1])  # the suite's derived-data cache, see above
    return tmp / "work", env


def glovedrv(bindir: Path, user_env: tuple[Path, dict[str, str]], *args: str) -> subprocess.CompletedProcess[str]:
    cwd, env = user_env
    r = subprocess.run([str(bindir / "glovedrv"), *args], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=COMMAND_S)
    assert r.returncode == 0, f"glovedrv {' '.join(args)} exited {r.returncode}:\n{r.stderr[-2000:]}"
    return r


def test_the_installed_wheel_works_from_an_empty_folder(installed, user_env, hand, camera):
    cwd, env = user_env
    posture_model_for(hand, camera)  # loads the suite's cached model (builds it once on a fresh machine)

    # the installed package, not the source tree, answers
    where = subprocess.run([str(installed / "python"), "-c", "import glovedrv; print(glovedrv.__file__)"],
                           cwd=cwd, env=env, capture_output=True, text=True, check=True, timeout=COMMAND_S)
    assert Path(where.stdout.strip()).is_relative_to(installed.parent)
    # the built-in profiles' posture models ship in the wheel: nothing to build with an empty cache
    fresh = {**env, "XDG_CACHE_HOME": str(cwd / "empty-cache")}
    shipped = subprocess.run([str(installed / "python"), "-c",
                              "from glovedrv.profile.io import load_hand_profile as p\n"
                              "from glovedrv.temporal.posture_model import is_cached\n"
                              "print(is_cached(p('default_right')), is_cached(p('default_left')))"],
                             cwd=cwd, env=fresh, capture_output=True, text=True, check=True, timeout=COMMAND_S)
    assert shipped.stdout.split() == ["True", "True"], shipped.stderr[-2000:]

    assert glovedrv(installed, user_env, "--version").stdout.strip() == f"glovedrv {VERSION}"
    plugins = glovedrv(installed, user_env, "plugins").stdout
    assert "source synthetic" in plugins and "(built-in)" in plugins
    assert "render" in glovedrv(installed, user_env, "bench").stdout.split()

    # built-in profile and motion -> frames with truth -> estimates
    out = glovedrv(installed, user_env, "render", "--motion", "open_to_fist", "--frames", "3", "--out", "frames").stdout
    assert "3 frames" in out
    truth = [json.loads(line) for line in (cwd / "frames" / "truth.jsonl").read_text().splitlines()]
    assert len(truth) == 3 and (cwd / "frames" / "000002.png").is_file()
    estimated = glovedrv(installed, user_env, "estimate", "--json", "--profile", "default_right", "frames").stdout
    est = [json.loads(line) for line in estimated.splitlines()]
    assert len(est) == 3
    angles = [v for e in est for f in e["angles_deg"].values() for v in f.values()]
    assert len(angles) == 60 and np.isfinite(angles).all()

    # the daemon streams to a loopback socket on an ephemeral port
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(COMMAND_S)
        port = rx.getsockname()[1]
        proc = subprocess.Popen([str(installed / "glovedrv"), "run", "--source", "synthetic", "--duration", "3",
                                 "--profile", "default_right", "--sink", f"udp://127.0.0.1:{port}"],
                                cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            packet = decode(rx.recv(65536))  # blocks until the first datagram arrives
            _, err = proc.communicate(timeout=COMMAND_S)  # then the run ends by itself after its duration
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0, err[-2000:]
    assert np.isfinite(packet.angles_deg).all()

    # the user's store is created under the fresh HOME
    glovedrv(installed, user_env, "profile", "create", "me", "--hand-length", "190", "--hand-breadth", "86")
    store = Path(env["HOME"]) / ".config" / "glovedrv"
    assert (store / "hands" / "me.yaml").is_file()
    glovedrv(installed, user_env, "setup", "alice", "--source", "synthetic", "--yes", "--frames", "8",
             "--table-poses", "2000", "--workers", "1", "--calibration-fps", "5")
    assert (store / "hands" / "alice.yaml").is_file() and (store / "tables" / "alice" / "tables.yaml").is_file()
    listed = glovedrv(installed, user_env, "profile", "list").stdout
    assert "alice" in listed and "default_right" in listed
    assert not list(cwd.glob("**/*.yaml")), "nothing but the rendered frames is written to the working folder"
