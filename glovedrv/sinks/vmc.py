"""VMC protocol sink: the finger bones of a Unity humanoid, as a VMC "performer" sends them (docs/vmc.md).

``vmc://HOST:PORT?rate=60`` (default ``127.0.0.1:39539``, the port VMC receivers --
"marionettes" such as VSeeFace, VNyan, Warudo, EVMC4U -- listen on). One OSC bundle
per estimate (python-osc):

- ``/VMC/Ext/OK`` (int loaded = 1, int calibration state = 3 calibrated, int calibration
  mode = 0 normal, int tracking status: 1 while the hand is present, 0 once it is lost);
- ``/VMC/Ext/T`` (float seconds since the sink opened);
- ``/VMC/Ext/Bone/Pos`` (string name, float position x y z in metres, float local
  rotation quaternion x y z w) for the 15 finger bones of the estimate's hand,
  ``RightThumbProximal`` ... ``RightLittleDistal`` (:data:`BONES`; Unity
  ``HumanBodyBones`` names). While the hand is lost no bones are sent, so a
  receiver falls back to its own idle pose.

Frame: Unity's (left-handed: +x right, +y up, +z forward), the avatar in the VRM
T-pose (arms along +-x, palms down, each thumb 45 deg forward in the horizontal
plane), where every bone's local rotation is the identity. A bone's local
rotation turns it away from the T-pose by the glovedrv joint angles:

==================  ======================  =======================  =====================
bone                right hand axis         left hand axis           angle
==================  ======================  =======================  =====================
<F>Proximal         -y (then) -z            +y (then) +z             mp_abd, then mp_flex
<F>Intermediate     -z                      +z                       pip
<F>Distal           -z                      +z                       dip
ThumbProximal       -y (then) (1,0,-1)/r2   +y (then) (1,0,1)/r2     cm_radial, cm_palmar
ThumbIntermediate   (1, 0, -1)/sqrt 2       (1, 0, 1)/sqrt 2         mp
ThumbDistal         (1, 0, -1)/sqrt 2       (1, 0, 1)/sqrt 2         ip
==================  ======================  =======================  =====================

Flexion turns a finger toward the palm (-y); positive ``mp_abd`` toward the thumb (+z),
positive ``cm_radial`` away from the index finger. The proximal rotation is
``q(abduction) * q(flexion)``: flexion about the finger's own axis, abduction about
the palm's normal. Positions are the bones' local offsets in the T-pose from the hand
profile's geometry (MP / CM joint centres, phalanx lengths), in metres.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import numpy.typing as npt
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder

from glovedrv.hookspecs import Register, hookimpl
from glovedrv.joints import CM_PALMAR, CM_RADIAL, DIP, FINGERS, MP_ABD, MP_FLEX, PIP, T_IP, T_MP
from glovedrv.profile.models import HandProfile
from glovedrv.sinks import HandGate, NetTarget, parse_net_url, query_float
from glovedrv.sinks.osc import BundleSink
from glovedrv.sinks.osc import osc_message as _msg
from glovedrv.types import Estimate

log = logging.getLogger(__name__)

DEFAULT_PORT = 39539
DEFAULT_RATE_HZ = 60.0
SEGMENTS = ("Proximal", "Intermediate", "Distal")
_UNITY_FINGER = {"thumb": "Thumb", "index": "Index", "middle": "Middle", "ring": "Ring", "little": "Little"}
# the 15 bones of one hand, FINGERS order, proximal to distal
BONES: dict[str, tuple[str, ...]] = {
    side: tuple(f"{side.capitalize()}{_UNITY_FINGER[f]}{s}" for f in FINGERS for s in SEGMENTS)
    for side in ("right", "left")
}
Quat = npt.NDArray[np.float64]  # (4,) x, y, z, w
_R2 = 1.0 / np.sqrt(2.0)


def _axes(side: str) -> dict[str, npt.NDArray[np.float64]]:
    """Rotation axes of one hand (Unity frame), as in the module docstring's table."""
    s = 1.0 if side == "left" else -1.0
    return {"flex": np.array([0.0, 0.0, s]), "abd": np.array([0.0, s, 0.0]),
            "thumb_flex": np.array([_R2, 0.0, s * _R2]), "thumb_radial": np.array([0.0, s, 0.0])}


AXES = {side: _axes(side) for side in ("right", "left")}


def quat(axis: npt.ArrayLike, angle_deg: float) -> Quat:
    """Unit quaternion (x, y, z, w) of a rotation by ``angle_deg`` about the unit ``axis``."""
    h = np.radians(angle_deg) / 2.0
    return np.append(np.asarray(axis, dtype=float) * np.sin(h), np.cos(h))


def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product ``a * b`` (apply ``b`` first), (x, y, z, w) order."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def bone_rotations(angles_deg: npt.ArrayLike, side: str) -> npt.NDArray[np.float64]:
    """(15, 4) local rotations of :data:`BONES` ``[side]`` for (5, 4) glovedrv angles in degrees."""
    a = np.nan_to_num(np.asarray(angles_deg, dtype=float))
    ax = AXES[side]
    out = np.empty((15, 4))
    t = a[0]
    out[0] = quat_mul(quat(ax["thumb_radial"], t[CM_RADIAL]), quat(ax["thumb_flex"], t[CM_PALMAR]))
    out[1] = quat(ax["thumb_flex"], t[T_MP])
    out[2] = quat(ax["thumb_flex"], t[T_IP])
    for i in range(1, 5):
        f = a[i]
        out[3 * i] = quat_mul(quat(ax["abd"], f[MP_ABD]), quat(ax["flex"], f[MP_FLEX]))
        out[3 * i + 1] = quat(ax["flex"], f[PIP])
        out[3 * i + 2] = quat(ax["flex"], f[DIP])
    return out


def _unity_m(p_mm: npt.ArrayLike, side: str) -> npt.NDArray[np.float64]:
    """A canonical (right-hand) glovedrv hand-frame point -> the T-pose Unity frame of ``side``, metres.

    Hand frame: +y toward the fingers, +z out of the back of the hand, thumb toward -x.
    """
    x, y, z = np.asarray(p_mm, dtype=float) / 1000.0
    return np.array([y if side == "right" else -y, z, -x])


def bone_positions(prof: HandProfile, side: str) -> npt.NDArray[np.float64]:
    """(15, 3) local T-pose positions (metres, parent frame) of :data:`BONES` ``[side]`` from the profile."""
    out = np.empty((15, 3))
    out_dir = 1.0 if side == "right" else -1.0
    thumb = prof.fingers.thumb
    d = np.array([out_dir * _R2, 0.0, _R2])  # the T-pose thumb: 45 deg forward
    out[0] = _unity_m(thumb.base_mm, side)
    out[1] = d * thumb.lengths_mm.metacarpal / 1000.0
    out[2] = d * thumb.lengths_mm.proximal / 1000.0
    for i, f in enumerate(FINGERS[1:], start=1):
        g = getattr(prof.fingers, f)
        out[3 * i] = _unity_m(g.base_mm, side)
        out[3 * i + 1] = [out_dir * g.lengths_mm.proximal / 1000.0, 0.0, 0.0]
        out[3 * i + 2] = [out_dir * g.lengths_mm.middle / 1000.0, 0.0, 0.0]
    return out


def _profile(ctx: Any) -> HandProfile:
    prof = getattr(ctx, "hand", None)
    if prof is not None:
        return prof
    from glovedrv.profile.io import load_hand_profile

    return load_hand_profile("default_right")


class VmcSink(BundleSink):
    """Sends each (rate-capped) estimate as one VMC bundle of the estimate's hand's finger bones."""

    def __init__(self, url: str, ctx: Any = None) -> None:
        super().__init__()
        self.target: NetTarget = parse_net_url(url, scheme="vmc", default_port=DEFAULT_PORT, allowed=("rate",))
        self.name = url
        self.rate_hz = query_float(self.target, "rate", DEFAULT_RATE_HZ, lo=0.0, hi=1000.0)
        self._gate = HandGate(self.rate_hz)
        prof = _profile(ctx)
        self._positions = {side: bone_positions(prof, side) for side in ("right", "left")}
        self._t0_ns: int | None = None
        self.skipped = 0  # estimates held back by the rate cap

    def open(self) -> None:
        super().open()
        if self._t0_ns is None:
            self._t0_ns = time.monotonic_ns()

    def build_bundle(self, est: Estimate, now_ns: int | None = None) -> bytes:
        """The bundle for one estimate (no rate cap): OK, T, and the bones while the hand is present."""
        now = time.monotonic_ns() if now_ns is None else now_ns
        t_s = (now - (self._t0_ns if self._t0_ns is not None else now)) / 1e9
        bb = OscBundleBuilder(IMMEDIATELY)
        bb.add_content(_msg("/VMC/Ext/OK", 1, 3, 0, 1 if est.hand_present else 0))
        bb.add_content(_msg("/VMC/Ext/T", float(t_s)))
        if est.hand_present:
            side = "left" if est.hand == "left" else "right"
            rot = bone_rotations(est.angles_deg, side)
            pos = self._positions[side]
            for k, name in enumerate(BONES[side]):
                bb.add_content(_msg("/VMC/Ext/Bone/Pos", name, *(float(v) for v in pos[k]),
                                    *(float(v) for v in rot[k])))
        return bb.build().dgram


@hookimpl
def glovedrv_register_sinks(register: Register) -> None:
    """Built-in plugin: ``--sink vmc://HOST:PORT`` (docs/vmc.md)."""
    register("vmc", lambda url, ctx: VmcSink(url, ctx))
