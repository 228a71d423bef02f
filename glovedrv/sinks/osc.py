"""OSC sink (python-osc): one bundle per frame, glovedrv addresses and VRChat avatar parameters.

``osc://HOST:PORT?rate=30&map=both&prefix=/glovedrv`` (docs/protocol.md):

- ``map=glovedrv``: ``/glovedrv/<finger>/<joint>`` float degrees (20 messages),
  ``/glovedrv/<finger>/visible`` bool, ``/glovedrv/<finger>/confidence`` float,
  ``/glovedrv/<finger>/source`` string, ``/glovedrv/hand`` string,
  ``/glovedrv/hand_present`` bool, ``/glovedrv/seq`` int,
  ``/glovedrv/wrist/position_mm`` and ``/glovedrv/wrist/rotation_deg`` three floats (only when the marker was seen).
- ``map=vrchat``: ``/avatar/parameters/<Hand><Finger>Curl`` float 0..1 and
  ``/avatar/parameters/<Hand><Finger>Splay`` float -1..1 (OpenGloves-style names,
  e.g. ``LeftIndexCurl``); ``map=both`` (default) sends both in one bundle.
- ``rate``: at most this many bundles per second (default 30; 0 = every frame);
  estimates in between are skipped (counted in ``skipped``).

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
from glovedrv.joints import FINGERS, JOINTS, AnglesDeg
from glovedrv.sinks import DatagramSink, NetTarget, parse_net_url, query_float
from glovedrv.types import Estimate

log = logging.getLogger(__name__)

DEFAULT_PORT = 9000  # VRChat's OSC input port
DEFAULT_RATE_HZ = 30.0
MAPS = ("glovedrv", "vrchat", "both")
VRCHAT_PREFIX = "/avatar/parameters"

# Default joint ranges (Table 2.2, docs/method.md §1) when no profile is given: (5, 4) lo / hi degrees.
_DEFAULT_LO = np.array([[0, 0, 0, 0]] + [[0, -25, 0, 0]] * 4, dtype=float)
_DEFAULT_HI = np.array([[90, 60, 60, 80]] + [[90, 25, 100, 80]] * 4, dtype=float)


def curl_splay(angles: AnglesDeg, lo: AnglesDeg = _DEFAULT_LO, hi: AnglesDeg = _DEFAULT_HI
               ) -> tuple[np.ndarray, np.ndarray]:
    """Per finger curl 0..1 and splay -1..1 from (5, 4) degrees and the (5, 4) joint ranges.

    Curl = (sum of the flexion joints - their minimum) / (their range): fingers mp_flex + pip + dip,
    thumb cm_palmar + mp + ip (the thumb total angle T of docs/method.md §8). Splay: fingers mp_abd
    scaled by the larger of |lo|, |hi| (positive toward the thumb); thumb cm_radial mapped from its
    range onto -1..1. Both are clipped. Returns two (5,) float arrays in FINGERS order.
    """
    a = np.asarray(angles, dtype=float)
    cols = [0, 2, 3]
    s = a[:, cols].sum(axis=1)
    s_lo = lo[:, cols].sum(axis=1)
    s_hi = hi[:, cols].sum(axis=1)
    curl = np.clip((s - s_lo) / np.maximum(s_hi - s_lo, 1e-9), 0.0, 1.0)
    splay = np.empty(5)
    span = np.maximum(np.maximum(np.abs(lo[1:, 1]), np.abs(hi[1:, 1])), 1e-9)
    splay[1:] = a[1:, 1] / span
    splay[0] = 2.0 * (a[0, 1] - lo[0, 1]) / max(hi[0, 1] - lo[0, 1], 1e-9) - 1.0
    return curl, np.clip(splay, -1.0, 1.0)


def _limits_from_ctx(ctx: Any) -> tuple[np.ndarray, np.ndarray]:
    hand = getattr(ctx, "hand", None)
    if hand is None:
        return _DEFAULT_LO, _DEFAULT_HI
    from glovedrv.synergy import limit_arrays

    return limit_arrays(hand)


def _msg(address: str, *args: Any) -> Any:
    b = OscMessageBuilder(address)
    for v in args:
        b.add_arg(v)
    return b.build()


def capture_wallclock_s(timestamp_ns: int, now_mono_ns: int | None = None, now_wall_s: float | None = None) -> float:
    """Wall-clock seconds of a monotonic capture timestamp; IMMEDIATELY when it is not plausible."""
    mono = time.monotonic_ns() if now_mono_ns is None else now_mono_ns
    wall = time.time() if now_wall_s is None else now_wall_s
    age_s = (mono - int(timestamp_ns)) / 1e9
    if not 0.0 <= age_s < 60.0:
        return IMMEDIATELY
    return wall - age_s


class OscSink(DatagramSink):
    """Sends one OSC bundle per (rate-capped) estimate."""

    def __init__(self, url: str, ctx: Any = None) -> None:
        super().__init__()
        self.target: NetTarget = parse_net_url(url, scheme="osc", default_port=DEFAULT_PORT,
                                               allowed=("rate", "map", "prefix"))
        self.map = self.target.query.get("map", "both")
        if self.map not in MAPS:
            raise SinkError(f"{url}: map={self.map!r} is not one of {', '.join(MAPS)}")
        self.rate_hz = query_float(self.target, "rate", DEFAULT_RATE_HZ, lo=0.0, hi=1000.0)
        prefix = self.target.query.get("prefix", "/glovedrv").rstrip("/")
        if not prefix.startswith("/") or " " in prefix or "#" in prefix:
            raise SinkError(f"{url}: prefix={prefix!r} must be an OSC address like /glovedrv")
        self.prefix = prefix
        self.name = url
        self._lo, self._hi = _limits_from_ctx(ctx)
        self._period_ns = int(1e9 / self.rate_hz) if self.rate_hz > 0 else 0
        self._due_ns = 0
        self._joint_addr = [[f"{prefix}/{f}/{j}" for j in JOINTS[f]] for f in FINGERS]
        self.skipped = 0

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
            curl, splay = curl_splay(a, self._lo, self._hi)
            side = "Left" if est.hand == "left" else "Right"
            for i, f in enumerate(FINGERS):
                name = f"{VRCHAT_PREFIX}/{side}{f.capitalize()}"
                bb.add_content(_msg(f"{name}Curl", float(curl[i])))
                bb.add_content(_msg(f"{name}Splay", float(splay[i])))
        return bb.build().dgram

    def send(self, estimate: Estimate) -> None:
        self._check_open()
        if self._period_ns:
            now = time.monotonic_ns()
            if now < self._due_ns - self._period_ns // 4:  # a quarter period of slack for frame jitter
                self.skipped += 1
                return
            nxt = self._due_ns + self._period_ns  # keep a fixed grid while on time, restart it when late
            self._due_ns = nxt if nxt >= now else now + self._period_ns
        data = self.build_bundle(estimate)
        self._send_datagram(data, "bundle")


def make_osc_sink(url: str, ctx: Any = None) -> OscSink:
    return OscSink(url, ctx)
