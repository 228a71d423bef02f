"""OSC sink (python-osc): one bundle per frame, glovedrv addresses and/or VRChat avatar parameters.

``osc://HOST:PORT?rate=30&map=vrchat&names=vrchat&prefix=/glovedrv&profile=vrchat`` (docs/protocol.md):

- ``map=glovedrv``: ``/glovedrv/<finger>/<joint>`` float degrees (20 messages),
  ``/glovedrv/<finger>/visible`` bool, ``/glovedrv/<finger>/confidence`` float,
  ``/glovedrv/<finger>/source`` string, ``/glovedrv/hand`` string,
  ``/glovedrv/hand_present`` bool (false = hand lost), ``/glovedrv/seq`` int,
  ``/glovedrv/wrist/position_mm`` and ``/glovedrv/wrist/rotation_deg`` three floats (only when the marker was seen).
- ``map=vrchat``: avatar parameters ``/avatar/parameters/<name>``: per finger a curl
  float 0..1 and a splay float -1..1, and a bool "hand present". ``names`` picks the
  parameter names (:data:`NAME_STYLES`): ``vrchat`` (default) ``RightIndexCurl``,
  ``RightLittleSplay``, ``RightHandPresent`` (Unity humanoid finger names,
  capitalised hand); ``opengloves`` ``rightIndexCurl``, ``rightPinkySplay``,
  ``rightHandPresent`` (the names the OpenGloves driver's OSC output uses for splay;
  it sends no curl, glovedrv adds curl in the same style).
- ``map=both``: both in one bundle. The default is ``vrchat`` for a VRChat target
  (port 9000, VRChat's OSC input, or ``profile=vrchat``), which ignores other
  addresses; ``both`` otherwise.
- ``rate``: at most this many bundles per second (default 30; 0 = every frame), on a
  fixed schedule of capture times that passes every frame of a camera at that rate
  (:class:`glovedrv.sinks.RateLimiter`, one per hand); a change of "hand present" is sent at once.
  Estimates held back are counted in ``skipped`` and are not "sent".

The bundle's timetag is the frame's capture time as wall-clock (NTP) time.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from glovedrv.errors import SinkError
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.joints import FINGERS, JOINTS, AnglesDeg
from glovedrv.sinks import DatagramSink, HandGate, NetTarget, parse_net_url, query_float
from glovedrv.types import Estimate

log = logging.getLogger(__name__)

DEFAULT_PORT = 9000  # VRChat's OSC input port
DEFAULT_RATE_HZ = 30.0
VRCHAT_PORT = 9000
MAPS = ("glovedrv", "vrchat", "both")
PROFILES = ("vrchat", "generic")
VRCHAT_PREFIX = "/avatar/parameters"
# avatar parameter name styles: (hand names, finger names in FINGERS order)
NAME_STYLES: dict[str, tuple[dict[str, str], tuple[str, ...]]] = {
    "vrchat": ({"right": "Right", "left": "Left"}, ("Thumb", "Index", "Middle", "Ring", "Little")),
    "opengloves": ({"right": "right", "left": "left"}, ("Thumb", "Index", "Middle", "Ring", "Pinky")),
}


def avatar_parameter_names(hand: str, style: str = "vrchat") -> tuple[list[str], list[str], str]:
    """(curl names, splay names, hand-present name) of one hand, FINGERS order, without the prefix."""
    hands, fingers = NAME_STYLES[style]
    h = hands["left" if hand == "left" else "right"]
    return [f"{h}{f}Curl" for f in fingers], [f"{h}{f}Splay" for f in fingers], f"{h}HandPresent"

# Default joint ranges (Table 2.2, docs/method.md §1) when no profile is given: (5, 4) lo / hi degrees.
_DEFAULT_LO = np.array([[0, 0, 0, 0]] + [[0, -25, 0, 0]] * 4, dtype=float)
_DEFAULT_HI = np.array([[90, 60, 60, 80]] + [[90, 25, 100, 80]] * 4, dtype=float)


def curl_splay(angles: AnglesDeg, lo: AnglesDeg = _DEFAULT_LO, hi: AnglesDeg = _DEFAULT_HI,
               hand: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """Per finger curl 0..1 and splay -1..1 from (5, 4) degrees and the (5, 4) joint ranges.

    Curl = (sum of the flexion joints - their minimum) / (their range): fingers mp_flex + pip + dip,
    thumb cm_palmar + mp + ip (the thumb total angle T of docs/method.md §8). Splay: fingers mp_abd
    scaled by the larger of |lo|, |hi| (positive toward the thumb); thumb cm_radial mapped from its
    range onto -1..1. Both are clipped. Returns two (5,) float arrays in FINGERS order. ``hand``: a hand
    profile whose ``curl_range`` (setup's open hand and fist) replaces the limits' sums where set.
    """
    a = np.asarray(angles, dtype=float)
    cols = [0, 2, 3]
    s = a[:, cols].sum(axis=1)
    s_lo = lo[:, cols].sum(axis=1)
    s_hi = hi[:, cols].sum(axis=1)
    if hand is not None:
        from glovedrv.profile.curl import curl_bounds_deg

        s_lo, s_hi = curl_bounds_deg(hand, s_lo, s_hi)
    curl = np.clip((s - s_lo) / np.maximum(s_hi - s_lo, 1e-9), 0.0, 1.0)
    splay = np.empty(5)
    span = np.maximum(np.maximum(np.abs(lo[1:, 1]), np.abs(hi[1:, 1])), 1e-9)
    splay[1:] = a[1:, 1] / span
    splay[0] = 2.0 * (a[0, 1] - lo[0, 1]) / max(hi[0, 1] - lo[0, 1], 1e-9) - 1.0
    return curl, np.clip(splay, -1.0, 1.0)


def _avatar_addresses(hand: str, style: str) -> tuple[list[str], list[str], str]:
    curl, splay, present = avatar_parameter_names(hand, style)
    p = VRCHAT_PREFIX
    return [f"{p}/{n}" for n in curl], [f"{p}/{n}" for n in splay], f"{p}/{present}"


def _limits_from_ctx(ctx: Any) -> tuple[np.ndarray, np.ndarray]:
    hand = getattr(ctx, "hand", None)
    if hand is None:
        return _DEFAULT_LO, _DEFAULT_HI
    from glovedrv.limits import limit_arrays

    return limit_arrays(hand)


def osc_message(address: str, *args: Any) -> Any:
    """One OSC message; python-osc infers each argument's type tag (float f, int i, str s, bool T/F)."""
    b = OscMessageBuilder(address)
    for v in args:
        b.add_arg(v)
    return b.build()


_msg = osc_message


def capture_wallclock_s(timestamp_ns: int, now_mono_ns: int | None = None, now_wall_s: float | None = None) -> float:
    """Wall-clock seconds of a monotonic capture timestamp; IMMEDIATELY when it is not plausible."""
    mono = time.monotonic_ns() if now_mono_ns is None else now_mono_ns
    wall = time.time() if now_wall_s is None else now_wall_s
    age_s = (mono - int(timestamp_ns)) / 1e9
    if not 0.0 <= age_s < 60.0:
        return IMMEDIATELY
    return wall - age_s


class BundleSink(DatagramSink):
    """What the OSC and VMC sinks share: one OSC bundle datagram per estimate their :class:`HandGate` admits.

    Subclasses set ``self._gate`` and implement :meth:`build_bundle`.
    """

    _gate: HandGate
    skipped: int  # estimates held back by the rate cap

    def build_bundle(self, est: Estimate) -> bytes:
        raise NotImplementedError

    def send(self, estimate: Estimate) -> bool:
        """Send the estimate's bundle; False when the rate cap held it back (nothing sent). A change of hand
        present / lost is sent whatever the rate."""
        self._check_open()
        if not self._gate.admit(estimate):
            self.skipped += 1
            return False
        self._send_datagram(self.build_bundle(estimate), "bundle")
        return True


class OscSink(BundleSink):
    """Sends one OSC bundle per (rate-capped) estimate."""

    def __init__(self, url: str, ctx: Any = None) -> None:
        super().__init__()
        self.target: NetTarget = parse_net_url(url, scheme="osc", default_port=DEFAULT_PORT,
                                               allowed=("rate", "map", "prefix", "names", "profile"))
        q = self.target.query
        profile = q.get("profile", "vrchat" if self.target.port == VRCHAT_PORT else "generic")
        if profile not in PROFILES:
            raise SinkError(f"{url}: profile={profile!r} is not one of {', '.join(PROFILES)}")
        self.map = q.get("map", "vrchat" if profile == "vrchat" else "both")
        if self.map not in MAPS:
            raise SinkError(f"{url}: map={self.map!r} is not one of {', '.join(MAPS)}")
        self.names = q.get("names", "vrchat")
        if self.names not in NAME_STYLES:
            raise SinkError(f"{url}: names={self.names!r} is not one of {', '.join(NAME_STYLES)}")
        self.rate_hz = query_float(self.target, "rate", DEFAULT_RATE_HZ, lo=0.0, hi=1000.0)
        prefix = self.target.query.get("prefix", "/glovedrv").rstrip("/")
        if not prefix.startswith("/") or " " in prefix or "#" in prefix:
            raise SinkError(f"{url}: prefix={prefix!r} must be an OSC address like /glovedrv")
        self.prefix = prefix
        self.name = url
        self._lo, self._hi = _limits_from_ctx(ctx)
        self._gate = HandGate(self.rate_hz)
        self._ctx = ctx
        self._joint_addr = [[f"{prefix}/{f}/{j}" for j in JOINTS[f]] for f in FINGERS]
        self._avatar = {h: _avatar_addresses(h, self.names) for h in ("right", "left")}
        self.skipped = 0  # estimates held back by the rate cap

    def build_bundle(self, est: Estimate) -> bytes:
        """The OSC bundle datagram for one estimate (no rate cap)."""
        bb = OscBundleBuilder(capture_wallclock_s(est.timestamp_ns))
        a = np.asarray(est.angles_deg, dtype=float)
        if self.map in ("glovedrv", "both"):
            p = self.prefix
            bb.add_content(_msg(f"{p}/seq", int(est.seq)))
            bb.add_content(_msg(f"{p}/hand", est.hand))
            bb.add_content(_msg(f"{p}/hand_present", bool(est.hand_present)))
            for i, f in enumerate(FINGERS):
                for k, addr in enumerate(self._joint_addr[i]):
                    bb.add_content(_msg(addr, float(a[i, k])))
                st = est.fingers.get(f)
                if st is not None:
                    bb.add_content(_msg(f"{p}/{f}/visible", bool(st.visible)))
                    bb.add_content(_msg(f"{p}/{f}/confidence", float(st.confidence)))
                    bb.add_content(_msg(f"{p}/{f}/source", str(st.source)))
            if est.wrist is not None:
                bb.add_content(_msg(f"{p}/wrist/position_mm", *(float(v) for v in est.wrist.position_mm)))
                bb.add_content(_msg(f"{p}/wrist/rotation_deg", *(float(v) for v in est.wrist.rotation_deg)))
        if self.map in ("vrchat", "both"):
            curl, splay = curl_splay(a, self._lo, self._hi, getattr(self._ctx, "hand", None))
            curl_addr, splay_addr, present_addr = self._avatar["left" if est.hand == "left" else "right"]
            for i in range(5):
                bb.add_content(_msg(curl_addr[i], float(curl[i])))
                bb.add_content(_msg(splay_addr[i], float(splay[i])))
            bb.add_content(_msg(present_addr, bool(est.hand_present)))
        return bb.build().dgram


def make_osc_sink(url: str, ctx: Any = None) -> OscSink:
    return OscSink(url, ctx)


@hookimpl
def glovedrv_register_sinks(register: Register) -> None:
    """Built-in plugin: ``--sink osc://HOST:PORT``."""
    register("osc", make_osc_sink)
