"""Shared fixtures. Every test that touches the user store gets its own GLOVEDRV_HOME."""

from __future__ import annotations

import signal

import pytest

from glovedrv.kinematics import HandGeometry
from glovedrv.profile import load_camera_profile, load_hand_profile


def pytest_configure(config):
    """A suite started in the background of a non-interactive shell (`nohup pytest &`, a CI step) inherits SIGINT
    ignored, and so would every daemon and command the tests start and then interrupt with Ctrl-C: give this
    process Python's own handler back, which its children do not inherit (they start with the default)."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True)
def _isolated_store(tmp_path_factory, monkeypatch):
    home = tmp_path_factory.mktemp("glovedrv_home")
    monkeypatch.setenv("GLOVEDRV_HOME", str(home))
    monkeypatch.setenv("GLOVEDRV_RUNTIME_DIR", str(home / "run"))
    yield home


@pytest.fixture(scope="session")
def hand():
    return load_hand_profile("default_right")


@pytest.fixture(scope="session")
def left_hand():
    return load_hand_profile("default_left")


@pytest.fixture(scope="session")
def camera():
    return load_camera_profile("webcam_640x480")


@pytest.fixture(scope="session")
def geom(hand):
    return HandGeometry.from_profile(hand)
