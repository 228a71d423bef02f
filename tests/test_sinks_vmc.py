"""VMC sink decoded by python-osc: the bundle, the Unity humanoid finger bones, their rotations and axes."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import ThreadingOSCUDPServer

from glovedrv.errors import SinkError
from glovedrv.joints import FINGERS
from glovedrv.sinks.vmc import BONES, VmcSink
from glovedrv.types import Estimate, FingerState

UNITY_FINGERS = ("Thumb", "Index", "Middle", "Ring", "Little")


class VmcReceiver:
    """A python-osc server (a stand-in marionette) collecting (address, args) per message."""

    def __init__(self) -> None:
        self.got: list[tuple[str, tuple]] = []
        self.bundles = threading.Semaphore(0)
        d = Dispatcher()
        d.set_default_handler(self._on)
        self.server = ThreadingOSCUDPServer(("127.0.0.1", 0), d)
        self.port = self.server.server_address[1]
        self._t = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)

    def _on(self, addr: str, *args: object) -> None:
        self.got.append((addr, args))
        if addr == "/VMC/Ext/T":  # the second message of every bundle
            self.bundles.release()

    def wait_bundles(self, n: int, timeout_s: float = 30.0) -> bool:  # a failure bound only
        return all(self.bundles.acquire(timeout=timeout_s) for _ in range(n))

    def bones(self) -> dict[str, tuple]:
        return {args[0]: args[1:] for a, args in self.got if a == "/VMC/Ext/Bone/Pos"}

    def __enter__(self) -> VmcReceiver:
        self._t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.shutdown()
        self.server.server_close()


def pose(**kw: float) -> np.ndarray:
    a = np.zeros((5, 4))
    for name, v in kw.items():
        f, j = name.split("_", 1)
        i = FINGERS.index(f)
        cols = ("cm_palmar", "cm_radial", "mp", "ip") if f == "thumb" else ("mp_flex", "mp_abd", "pip", "dip")
        a[i, cols.index(j)] = v
    return a


def est(angles: np.ndarray, hand: str = "right", present: bool = True, seq: int = 0) -> Estimate:
    return Estimate(seq, time.monotonic_ns() + seq * 20_000_000, hand, angles, None,
                    {f: FingerState(True, "ik", 1.0) for f in FINGERS}, hand_present=present)


def receive(angles: np.ndarray, hand: str = "right") -> dict[str, tuple]:
    with VmcReceiver() as rx, VmcSink(f"vmc://127.0.0.1:{rx.port}?rate=0") as sink:
        assert sink.send(est(angles, hand))
        assert rx.wait_bundles(1)
    return rx.bones()


def angle_axis(q: tuple) -> tuple[float, np.ndarray]:
    x, y, z, w = q
    s = math.sqrt(x * x + y * y + z * z)
    return math.degrees(2 * math.atan2(s, w)), np.array([x, y, z]) / (s or 1.0)


def rotate(q: tuple, v: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    u = np.array([x, y, z])
    return 2 * np.dot(u, v) * u + (w * w - np.dot(u, u)) * v + 2 * w * np.cross(u, v)


KNOWN = pose(thumb_cm_palmar=30, thumb_mp=20, thumb_ip=25, index_mp_flex=40, index_pip=60, index_dip=30,
             middle_mp_flex=55, middle_pip=70, middle_dip=45, ring_mp_flex=10, ring_pip=95, ring_dip=5,
             little_mp_flex=80, little_pip=20, little_dip=60)


@pytest.mark.parametrize("hand", ["right", "left"])
def test_a_bundle_carries_ok_time_and_the_fifteen_finger_bones(hand):
    side = hand.capitalize()
    with VmcReceiver() as rx, VmcSink(f"vmc://127.0.0.1:{rx.port}?rate=0") as sink:
        sink.send(est(KNOWN, hand))
        assert rx.wait_bundles(1)
    addrs = [a for a, _ in rx.got]
    assert addrs[:2] == ["/VMC/Ext/OK", "/VMC/Ext/T"] and addrs[2:] == ["/VMC/Ext/Bone/Pos"] * 15
    assert rx.got[0][1] == (1, 3, 0, 1)  # loaded, calibrated, normal mode, tracking
    assert isinstance(rx.got[1][1][0], float)
    bones = rx.bones()
    assert list(bones) == [f"{side}{f}{s}" for f in UNITY_FINGERS for s in ("Proximal", "Intermediate", "Distal")]
    assert list(bones) == list(BONES[hand])
    for name, v in bones.items():
        assert len(v) == 7 and all(isinstance(x, float) and math.isfinite(x) for x in v), name


@pytest.mark.parametrize("hand", ["right", "left"])
def test_rotations_are_unit_quaternions_whose_angles_are_the_joint_angles(hand):
    bones = receive(KNOWN, hand)
    side = hand.capitalize()
    for i, f in enumerate(UNITY_FINGERS):
        cols = (0, 2, 3)  # cm_palmar / mp_flex, then mp / pip, then ip / dip (no abduction in this pose)
        for seg, col in zip(("Proximal", "Intermediate", "Distal"), cols, strict=True):
            q = bones[f"{side}{f}{seg}"][3:]
            assert math.isclose(sum(c * c for c in q), 1.0, abs_tol=1e-5)
            ang, _ = angle_axis(q)
            assert abs(ang - KNOWN[i, col]) < 0.5, (f, seg, ang, KNOWN[i, col])


@pytest.mark.parametrize(("hand", "s"), [("right", -1.0), ("left", 1.0)])
def test_bone_axes_follow_the_unity_t_pose(hand, s):
    """Fingers point along +x (right) / -x (left), palms down, thumbs 45 deg forward (+z)."""
    side = hand.capitalize()
    finger_dir = np.array([-s, 0.0, 0.0])
    bones = receive(KNOWN, hand)
    for f in UNITY_FINGERS[1:]:
        for seg in ("Proximal", "Intermediate", "Distal"):
            _, axis = angle_axis(bones[f"{side}{f}{seg}"][3:])
            assert np.allclose(axis, [0, 0, s], atol=1e-5), (f, seg, axis)  # flexion about the forward axis
            tip = rotate(bones[f"{side}{f}{seg}"][3:], finger_dir)
            assert tip[1] < 0  # ... toward the palm (down)
    thumb_dir = np.array([-s, 0.0, 1.0]) / math.sqrt(2)
    for seg in ("Proximal", "Intermediate", "Distal"):
        q = bones[f"{side}Thumb{seg}"][3:]
        _, axis = angle_axis(q)
        assert np.allclose(axis, [1 / math.sqrt(2), 0, s / math.sqrt(2)], atol=1e-5)
        assert rotate(q, thumb_dir)[1] < 0  # thumb flexion toward the palm as well
    # abduction: about the vertical axis, positive toward the thumb (forward, +z); cm_radial away from the index
    bones = receive(pose(index_mp_abd=15, little_mp_abd=-10, thumb_cm_radial=20), hand)
    for name, deg, sign in ((f"{side}IndexProximal", 15, 1), (f"{side}LittleProximal", 10, -1)):
        ang, axis = angle_axis(bones[name][3:])
        assert abs(ang - deg) < 0.5 and np.allclose(abs(axis[1]), 1.0, atol=1e-5)
        assert sign * rotate(bones[name][3:], finger_dir)[2] > 0
    ang, axis = angle_axis(bones[f"{side}ThumbProximal"][3:])
    assert abs(ang - 20) < 0.5 and np.allclose(axis, [0, s, 0], atol=1e-5)
    moved = rotate(bones[f"{side}ThumbProximal"][3:], thumb_dir)
    assert abs(moved[0]) < abs(thumb_dir[0])  # further from the index finger's direction


def test_positions_are_the_profiles_geometry_in_metres(hand):
    bones = receive(KNOWN)
    px = bones["RightIndexIntermediate"][:3]
    assert px == pytest.approx((hand.fingers.index.lengths_mm.proximal / 1000, 0, 0), abs=1e-6)
    left = receive(KNOWN, "left")
    assert left["LeftIndexIntermediate"][0] == pytest.approx(-px[0], abs=1e-6)
    base = bones["RightMiddleProximal"][:3]  # MP joint of the middle finger, ahead (+x) of the hand bone
    assert 0.03 < base[0] < 0.15


def test_a_lost_hand_stops_the_bones_and_reports_tracking_lost():
    with VmcReceiver() as rx, VmcSink(f"vmc://127.0.0.1:{rx.port}?rate=1") as sink:
        assert sink.send(est(KNOWN, seq=0))
        assert sink.send(est(KNOWN, present=False, seq=1))  # sent although rate-capped: a change
        assert not sink.send(est(KNOWN, present=False, seq=2))
        assert sink.send(est(KNOWN, seq=3))
        assert rx.wait_bundles(3)
    per_bundle: list[list[str]] = []
    for a, args in rx.got:
        if a == "/VMC/Ext/OK":
            per_bundle.append([f"OK{args[3]}"])
        else:
            per_bundle[-1].append(a)
    assert [b[0] for b in per_bundle] == ["OK1", "OK0", "OK1"]
    assert [b.count("/VMC/Ext/Bone/Pos") for b in per_bundle] == [15, 0, 15]


def test_urls_and_registration(hand, camera):
    from glovedrv.hookspecs import ComponentContext
    from glovedrv.plugins import collect, get_plugin_manager

    s = VmcSink("vmc://")
    assert (s.target.host, s.target.port, s.rate_hz) == ("127.0.0.1", 39539, 60.0)
    for bad, msg in [("vmc://h:1?rate=-2", "rate"), ("vmc://h:1?map=x", "unknown option"), ("osc://h:1", "vmc://")]:
        with pytest.raises(SinkError, match=msg):
            VmcSink(bad)
    registry = collect(get_plugin_manager(load_entrypoints=False))
    sink = registry.sink("vmc://127.0.0.1:39539", ComponentContext(hand, camera))
    assert isinstance(sink, VmcSink)
