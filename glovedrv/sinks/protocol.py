"""The glovedrv UDP packet, version 1: encode an Estimate, decode a datagram (docs/protocol.md).

Little-endian, fixed size :data:`PACKET_SIZE` (176 bytes)::

    offset size type      field
     0      4   char[4]   magic b"GLVD"
     4      1   uint8     version (1)
     5      1   uint8     flags: bit0 hand_present, bit1 wrist_valid
     6      1   uint8     hand: 0 right, 1 left
     7      1   uint8     finger count (5)
     8      4   uint32    packet counter: +1 per datagram of this sink, wraps (loss = gaps here)
    12      4   uint32    sender_latency_us: capture -> packet built, on the sender (0xFFFFFFFF unknown)
    16      8   uint64    seq: the frame's sequence number (gaps here = frames the daemon skipped)
    24      8   uint64    timestamp_ns: capture time, sender's CLOCK_MONOTONIC
    32     80   float32[20] angles, degrees, flat joint order
   112     12   float32[3]  wrist position_mm (camera frame); 0 when not wrist_valid
   124     12   float32[3]  wrist rotation_deg (roll, pitch, yaw); 0 when not wrist_valid
   136     40   5 x {uint8 visible, uint8 source code, uint16 reserved 0, float32 confidence 0..1}

Source codes are :data:`SOURCE_CODES`, the one table of them: the HID report
(:mod:`glovedrv.sinks.hid.descriptor`) derives its 4-bit codes from it. A name not
in the table is sent as :data:`OTHER_CODE` (255).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from glovedrv.joints import FINGERS, AnglesDeg
from glovedrv.pose import WristPose
from glovedrv.types import Estimate, FingerState

MAGIC = b"GLVD"
VERSION = 1
FLAG_HAND_PRESENT = 0x01
FLAG_WRIST_VALID = 0x02
HANDS = ("right", "left")

# Estimate.fingers[f].source -> code on the wire: every built-in strategy, plus "none" (no hand), "synergy",
# "truth" (the truth pipeline). Codes stay below 15 so that the HID report's 4-bit field carries them all.
KNOWN_SOURCE_CODES: dict[str, int] = {
    "none": 0,
    "ik": 1,
    "table": 2,
    "aspect_table": 3,
    "continuation": 4,
    "shadow": 5,
    "hold": 6,
    "synergy": 7,
    "truth": 8,
    "posture": 9,
    "continuation_plus": 10,
    "shadow_plus": 11,
    "out_of_view": 12,
    "outline": 13,  # reserved: the outline refiner keeps the source of the answer it refines
    "aspect_prior": 14,  # reserved: the hidden thumb's grasp prior answers with source aspect_table
}
OTHER_CODE = 255  # any source name not in the table (a third-party strategy)
SOURCE_CODES: dict[str, int] = {**KNOWN_SOURCE_CODES, "other": OTHER_CODE}
SOURCE_NAMES: dict[int, str] = {v: k for k, v in SOURCE_CODES.items()}

_HEADER = struct.Struct("<4sBBBBIIQQ")  # 32 bytes
_FULL = struct.Struct("<4sBBBBIIQQ20f3f3f" + "BBHf" * 5)
PACKET_SIZE = _FULL.size  # 176
_N_HEAD = 9  # values in the header
LATENCY_UNKNOWN = 0xFFFFFFFF


class PacketError(ValueError):
    """A datagram that is not a glovedrv packet of a version this code reads."""


@dataclass(frozen=True)
class Packet:
    """A decoded packet. ``angles_deg`` is (5, 4) float64, degrees, the standard joint order."""

    version: int
    counter: int  # per-sink datagram counter (uint32, wraps)
    sender_latency_us: int | None  # capture -> packet built on the sender; None when unknown
    seq: int
    timestamp_ns: int  # capture time on the sender's monotonic clock
    hand: str
    hand_present: bool
    angles_deg: AnglesDeg
    wrist: WristPose | None
    fingers: dict[str, FingerState]

    def to_estimate(self) -> Estimate:
        return Estimate(seq=self.seq, timestamp_ns=self.timestamp_ns, hand=self.hand,
                        angles_deg=self.angles_deg, wrist=self.wrist, fingers=self.fingers,
                        hand_present=self.hand_present)


def encode(est: Estimate, counter: int = 0, sender_latency_us: int | None = None) -> bytes:
    """Pack one estimate into a :data:`PACKET_SIZE`-byte datagram."""
    flags = FLAG_HAND_PRESENT if est.hand_present else 0
    if est.wrist is not None:
        flags |= FLAG_WRIST_VALID
        pos, rot = est.wrist.position_mm, est.wrist.rotation_deg
    else:
        pos = rot = (0.0, 0.0, 0.0)
    angles = np.asarray(est.angles_deg, dtype=float).reshape(-1)
    if angles.shape != (20,):
        raise ValueError(f"estimate angles must have shape (5, 4), got {np.shape(est.angles_deg)}")
    fingers: list[float | int] = []
    for f in FINGERS:
        st = est.fingers.get(f)
        if st is None:
            fingers += [0, 0, 0, 0.0]
        else:
            conf = min(1.0, max(0.0, float(st.confidence)))
            fingers += [1 if st.visible else 0, SOURCE_CODES.get(st.source, OTHER_CODE), 0, conf]
    try:
        hand = HANDS.index(est.hand)
    except ValueError:
        raise ValueError(f"estimate hand must be 'right' or 'left', got {est.hand!r}") from None
    lat = LATENCY_UNKNOWN if sender_latency_us is None else min(max(int(sender_latency_us), 0), LATENCY_UNKNOWN - 1)
    return _FULL.pack(MAGIC, VERSION, flags, hand, 5, int(counter) & 0xFFFFFFFF, lat,
                      int(est.seq) & 0xFFFFFFFFFFFFFFFF,
                      int(est.timestamp_ns) & 0xFFFFFFFFFFFFFFFF, *angles.tolist(), *pos, *rot, *fingers)


def decode(data: bytes) -> Packet:
    """Unpack a datagram; :class:`PacketError` says why it is not a valid version-1 packet."""
    if len(data) < _HEADER.size:
        raise PacketError(f"datagram of {len(data)} bytes is shorter than the {_HEADER.size}-byte header")
    magic, version, flags, hand, nfingers, *_rest = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise PacketError(f"bad magic {magic!r} (expected {MAGIC!r}; is the sender in json format?)")
    if version != VERSION:
        raise PacketError(f"packet version {version} is not supported (this reader knows version {VERSION})")
    if len(data) != PACKET_SIZE:
        raise PacketError(f"version-1 packet must be {PACKET_SIZE} bytes, got {len(data)}")
    if nfingers != 5 or hand > 1:
        raise PacketError(f"corrupt header (fingers={nfingers}, hand={hand})")
    v = _FULL.unpack(data)
    counter, lat, seq, ts = v[5:9]
    h = _N_HEAD
    angles = np.array(v[h:h + 20], dtype=np.float64).reshape(5, 4)
    pos, rot = v[h + 20:h + 23], v[h + 23:h + 26]
    wrist = WristPose(tuple(float(x) for x in pos), tuple(float(x) for x in rot)) \
        if flags & FLAG_WRIST_VALID else None  # type: ignore[arg-type]
    fingers: dict[str, FingerState] = {}
    for i, f in enumerate(FINGERS):
        vis, code, _res, conf = v[h + 26 + 4 * i: h + 30 + 4 * i]
        fingers[f] = FingerState(bool(vis), SOURCE_NAMES.get(code, "other"), float(conf))
    return Packet(version, counter, None if lat == LATENCY_UNKNOWN else lat, seq, ts, HANDS[hand],
                  bool(flags & FLAG_HAND_PRESENT), angles, wrist, fingers)
