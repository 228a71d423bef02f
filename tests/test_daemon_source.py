"""Which source `glovedrv run` opens: the profile's camera unless the synthetic one is asked for.

Camera and "already running" errors are one line, exit 2, and come before the pipeline is built.
"""

from __future__ import annotations

import os
import resource
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from cli_helpers import quick_run_argv, run_cli

from glovedrv.capture import devices
from glovedrv.cli import cmd_run
from glovedrv.cli.main import main
from glovedrv.errors import CaptureError, UsageError

ABSENT_INDEX = 63  # /dev/video63: no machine running these tests has that many cameras


def _camera_file(tmp_path: Path, device: int | str) -> Path:
    p = tmp_path / "mycam.yaml"
    p.write_text("schema_version: 1\nkind: camera\nname: mycam\nresolution: [640, 480]\nfps: 30.0\n"
                 "intrinsics: {fx: 554.26, fy: 554.26, cx: 319.5, cy: 239.5}\n"
                 f"device: {device}\n", encoding="utf-8")
    return p


def _no_pipeline(*_a, **_k):
    raise AssertionError("the pipeline was built before the source error")


@pytest.fixture
def alice(tmp_path, capsys):
    """Setup (synthetic frames) of hand profile alice with a camera profile whose device is absent."""
    cam = _camera_file(tmp_path, ABSENT_INDEX)
    assert main(["setup", "alice", "--source", "synthetic", "--camera", str(cam), "--yes", "--no-tables",
                 "--skip-colors"]) == 0
    capsys.readouterr()
    return "alice"


@pytest.mark.skipif(not sys.platform.startswith("linux") or Path(f"/dev/video{ABSENT_INDEX}").exists(),
                    reason="needs Linux and no /dev/video63")
def test_run_profile_after_setup_opens_the_profile_camera_and_fails_in_one_line(alice):
    env = dict(os.environ)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    res = subprocess.run([sys.executable, "-m", "glovedrv", "run", "--profile", alice], capture_output=True,
                         text=True, env=env, timeout=300)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    took = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)  # its CPU time, whatever the load
    print(f"run --profile {alice} -> exit {res.returncode} after {took:.2f} s of CPU")
    err = res.stderr.strip().splitlines()
    assert res.returncode == 2, res.stderr
    assert len(err) == 1, res.stderr  # no OpenCV warning, no traceback, no "synthetic" line
    assert err[0].startswith("glovedrv run: camera 63: no such device"), err
    assert took < 10.0  # loose: the point is that nothing slow (tables, models) ran first


def test_camera_error_comes_before_the_pipeline(alice, monkeypatch, capsys):
    monkeypatch.setattr(cmd_run, "make_pipeline", _no_pipeline)
    monkeypatch.setattr(devices, "_linux", lambda: False)  # the open path, with OpenCV opening nothing
    monkeypatch.setattr(devices, "_open", lambda dev: None)
    assert main(["run", "--profile", alice]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "camera 63: cannot be opened" in err[0]


def test_a_running_daemon_is_reported_before_the_pipeline(monkeypatch, capsys):
    from glovedrv.daemon.control import ControlServer, socket_path

    monkeypatch.setattr(cmd_run, "make_pipeline", _no_pipeline)
    with ControlServer(socket_path("glovedrv"), lambda req: {"ok": True, "status": {}}):
        assert main(["run", "--source", "synthetic", "--stats-interval", "0"]) == 2
    err = capsys.readouterr().err
    assert "another glovedrv daemon is running" in err and "Traceback" not in err


def test_a_synthetic_run_says_so_first(tmp_path):
    res = run_cli(quick_run_argv())
    assert res.returncode == 0, res.stderr
    first = res.stderr.splitlines()[0]
    assert "SYNTHETIC camera" in first and "open_to_fist" in first


@pytest.mark.parametrize("spec, want", [("0", 0), ("", 0), (None, 0), (3, 3), ("/dev/video2", "/dev/video2"),
                                        ("rtsp://127.0.0.1/cam", "rtsp://127.0.0.1/cam")])
def test_camera_specs(spec, want):
    assert devices.parse_camera_spec(spec) == want


def test_camera_foo_is_not_an_index_or_a_path(capsys):
    assert main(["run", "--source", "camera:foo"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not an index or a device path" in err[0]
    with pytest.raises(UsageError, match="not an index"):
        devices.parse_camera_spec("foo")


def test_probe_of_an_absent_node_opens_nothing(monkeypatch):
    monkeypatch.setattr(devices, "_linux", lambda: True)
    opened = []
    with pytest.raises(CaptureError, match="camera 63: no such device"):
        devices.probe_camera(ABSENT_INDEX, opener=opened.append)
    assert opened == []


class _FakeCap:
    def __init__(self, sizes):
        self.sizes, self.wh, self.released = sizes, (0, 0), False

    def isOpened(self):  # noqa: N802 - cv2.VideoCapture's name
        return True

    def set(self, prop, value):
        import cv2

        w, h = self.wh
        self.wh = (int(value), h) if prop == cv2.CAP_PROP_FRAME_WIDTH else (w, int(value))
        return True

    def get(self, prop):
        import cv2

        ok = self.wh if self.wh in self.sizes else self.sizes[-1]  # the driver clamps to what it has
        return ok[0] if prop == cv2.CAP_PROP_FRAME_WIDTH else ok[1]

    def release(self):
        self.released = True


def test_list_cameras_reports_index_and_resolutions(monkeypatch):
    monkeypatch.setattr(devices, "_linux", lambda: True)
    caps = {"/dev/video0": _FakeCap([(640, 480), (1280, 720)]), "/dev/video1": None}
    found = devices.list_cameras(opener=caps.__getitem__, nodes=lambda: [(0, "/dev/video0"), (1, "/dev/video1")])
    assert [c.index for c in found] == [0]
    assert found[0].resolutions == ((640, 480), (1280, 720)) and caps["/dev/video0"].released


def test_cameras_command_without_cameras_says_so(monkeypatch, capsys):
    monkeypatch.setattr(devices, "_linux", lambda: True)
    monkeypatch.setattr(devices, "video_nodes", lambda: [])
    assert main(["cameras"]) == 1
    assert capsys.readouterr().out.startswith("no cameras found")


def test_service_install_writes_the_profile_camera(alice, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    monkeypatch.setattr("glovedrv.cli.cmd_service._systemctl", lambda: None)  # never the real systemctl
    # a camera profile of alice's own, as setup from a camera source saves it
    from glovedrv.profile.io import load_camera_profile
    from glovedrv.profile.store import ProfileStore

    cam = load_camera_profile(str(_camera_file(tmp_path, 0))).model_copy(update={"name": "alice-camera"})
    ProfileStore().save(cam)
    assert main(["profile", "use", "--camera", "webcam_640x480"]) == 0
    assert main(["service", "install", "--print", "--profile", alice]) == 0
    exec_line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("ExecStart="))
    argv = shlex.split(exec_line.removeprefix("ExecStart="))
    assert argv[argv.index("--camera") + 1] == "alice-camera" and argv[argv.index("--profile") + 1] == alice


def test_setup_from_a_camera_remembers_its_device():
    from glovedrv.profile.store import ProfileStore
    from glovedrv.setup.wizard import SetupOptions, step_camera

    store = ProfileStore()
    said: list[str] = []
    cam, sel = step_camera(SetupOptions(name="bob", source="camera:1"), store, said.append)
    assert (sel, cam.name, cam.device) == ("bob-camera", "bob-camera", 1)
    assert store.load("bob-camera", "camera").device == 1
    assert cmd_run.resolve_profiles("bob", None) == ("bob", "bob-camera")  # run --profile bob opens camera 1
    cam2, sel2 = step_camera(SetupOptions(name="carol", source="synthetic"), store, said.append)
    assert sel2 == "webcam_640x480" and cam2.device is None  # the synthetic camera is not remembered
