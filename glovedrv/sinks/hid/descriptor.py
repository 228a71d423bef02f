"""The glovedrv glove's HID report descriptor (docs/hid.md), built from named items.

Usages (HID Usage Tables, checked against hid-tools' HUT data in the tests):

- VR Controls page ``0x03``: **Glove** ``0x04`` (CA) is the application
  collection; one **Flexor** ``0x03`` (CP) physical collection per finger, in
  the standard joint order (thumb, index, middle, ring, little).
- Ordinal page ``0x0A``: **Instance 1..4** name the four joints of a finger in
  joint column order (thumb: cm_palmar, cm_radial, mp, ip; fingers:
  mp_flex, mp_abd, pip, dip). The VR page has no per-joint usages; the HUT says
  VR controls rely on designators, which need a physical descriptor almost no
  host parses -- ordinals keep the joints distinguishable in any parser.
- Vendor page ``0xFF00`` (glovedrv): per-finger confidence / visible / source,
  hand flags and the wrist pose (see :data:`VENDOR_USAGES`).

No Generic Desktop or Button usages appear, so the kernel's hid-input maps no
evdev axes: the device is a hidraw-only node and never moves a cursor or acts
as a joystick.

Input report ``REPORT_ID`` (1), :data:`REPORT_SIZE` = 64 bytes including the ID
(fits one full-speed USB interrupt packet), little-endian:

=======  ====================================================================
bytes    content
=======  ====================================================================
0        report ID (1)
1-50     5 x finger: 4 x int16 joint angle, 0.01 deg, -18000..18000;
         uint8 confidence 0..100 %; bit 0 visible, bits 1-4 source code
         (:data:`SOURCE_CODES`), bits 5-7 padding
51       bit 0 left hand, bit 1 hand present, bit 2 wrist valid, bits 3-7 pad
52-57    wrist position x, y, z: int16, 0.1 mm, hand origin in the camera frame
58-63    wrist rotation roll, pitch, yaw: int16, 0.01 deg
=======  ====================================================================
"""

from __future__ import annotations

from dataclasses import dataclass

from glovedrv.joints import FINGERS
from glovedrv.sinks.protocol import KNOWN_SOURCE_CODES

# ---------------------------------------------------------------- usage pages and usages (HUT)

PAGE_VR = 0x03
PAGE_ORDINAL = 0x0A
PAGE_VENDOR = 0xFF00

USAGE_VR_FLEXOR = 0x03  # CP
USAGE_VR_GLOVE = 0x04  # CA

VENDOR_USAGES: dict[str, int] = {
    "confidence": 0x01,
    "visible": 0x02,
    "source": 0x03,
    "left_hand": 0x10,
    "hand_present": 0x11,
    "wrist_valid": 0x12,
    "wrist_x": 0x20,
    "wrist_y": 0x21,
    "wrist_z": 0x22,
    "wrist_roll": 0x23,
    "wrist_pitch": 0x24,
    "wrist_yaw": 0x25,
}

# Estimate.fingers[f].source -> 4-bit code in the report: the UDP protocol's table (docs/protocol.md),
# with "other" (any name not listed) = 15.
SOURCE_CODES: dict[str, int] = {**KNOWN_SOURCE_CODES, "other": 15}

REPORT_ID = 1
REPORT_SIZE = 64  # bytes, including the report ID
ANGLE_SCALE = 100.0  # logical units per degree (0.01 deg)
ANGLE_LIMIT = 18000  # logical min/max of an angle (+-180 deg)
POSITION_SCALE = 10.0  # logical units per mm (0.1 mm)
POSITION_LIMIT = 32767

# HID unit codes (HID 1.11 §6.2.2.7): system nibble, then the length nibble's exponent.
UNIT_NONE = 0x00
UNIT_DEGREES = 0x14  # English Rotation, length^1 = degrees
UNIT_CENTIMETRES = 0x11  # SI Linear, length^1 = cm (exponent -2 -> 0.1 mm)


# ---------------------------------------------------------------- short-item encoder

_MAIN, _GLOBAL, _LOCAL = 0, 1, 2
_SIZE_CODE = {0: 0, 1: 1, 2: 2, 4: 3}

INPUT_DATA_VAR_ABS = 0x02
INPUT_CONST_VAR_ABS = 0x03
COLLECTION_PHYSICAL = 0x00
COLLECTION_APPLICATION = 0x01


def _item(tag: int, kind: int, data: bytes) -> bytes:
    return bytes([(tag << 4) | (kind << 2) | _SIZE_CODE[len(data)]]) + data


def _unsigned(v: int) -> bytes:
    if v < 0:
        raise ValueError(f"unsigned item value {v} < 0")
    for n in (1, 2, 4):
        if v < 1 << (8 * n):
            return v.to_bytes(n, "little")
    raise ValueError(f"item value {v} does not fit in 4 bytes")


def _signed(v: int) -> bytes:
    for n in (1, 2, 4):
        lim = 1 << (8 * n - 1)
        if -lim <= v < lim:
            return v.to_bytes(n, "little", signed=True)
    raise ValueError(f"item value {v} does not fit in 4 bytes")


def usage_page(page: int) -> bytes:
    return _item(0x0, _GLOBAL, _unsigned(page))


def usage(u: int) -> bytes:
    return _item(0x0, _LOCAL, _unsigned(u))


def collection(kind: int) -> bytes:
    return _item(0xA, _MAIN, bytes([kind]))


def end_collection() -> bytes:
    return _item(0xC, _MAIN, b"")


def input_item(flags: int) -> bytes:
    return _item(0x8, _MAIN, bytes([flags]))


def report_id(rid: int) -> bytes:
    return _item(0x8, _GLOBAL, bytes([rid]))


def report_size(bits: int) -> bytes:
    return _item(0x7, _GLOBAL, _unsigned(bits))


def report_count(n: int) -> bytes:
    return _item(0x9, _GLOBAL, _unsigned(n))


def logical_range(lo: int, hi: int) -> bytes:
    return _item(0x1, _GLOBAL, _signed(lo)) + _item(0x2, _GLOBAL, _signed(hi))


def physical_range(lo: int, hi: int) -> bytes:
    return _item(0x3, _GLOBAL, _signed(lo)) + _item(0x4, _GLOBAL, _signed(hi))


def unit(code: int, exponent: int = 0) -> bytes:
    """Unit and Unit Exponent; the exponent is the spec's 4-bit two's complement nibble."""
    if not -8 <= exponent <= 7:
        raise ValueError(f"unit exponent {exponent} outside -8..7")
    return _item(0x6, _GLOBAL, _unsigned(code)) + _item(0x5, _GLOBAL, bytes([exponent & 0x0F]))


def _field(usages: list[int], *, lo: int, hi: int, bits: int, unit_code: int = UNIT_NONE, exponent: int = 0) -> bytes:
    out = b"".join(usage(u) for u in usages)
    out += logical_range(lo, hi) + physical_range(lo, hi) + unit(unit_code, exponent)
    return out + report_size(bits) + report_count(len(usages)) + input_item(INPUT_DATA_VAR_ABS)


def _padding(bits: int) -> bytes:
    return report_size(bits) + report_count(1) + input_item(INPUT_CONST_VAR_ABS)


def _flexor() -> bytes:
    v = VENDOR_USAGES
    return b"".join([
        usage_page(PAGE_VR), usage(USAGE_VR_FLEXOR), collection(COLLECTION_PHYSICAL),
        usage_page(PAGE_ORDINAL),
        _field([1, 2, 3, 4], lo=-ANGLE_LIMIT, hi=ANGLE_LIMIT, bits=16, unit_code=UNIT_DEGREES, exponent=-2),
        usage_page(PAGE_VENDOR),
        _field([v["confidence"]], lo=0, hi=100, bits=8),
        _field([v["visible"]], lo=0, hi=1, bits=1),
        _field([v["source"]], lo=0, hi=15, bits=4),
        _padding(3),
        end_collection(),
    ])


def build_descriptor() -> bytes:
    """The report descriptor bytes (see the module docstring for the report layout)."""
    v = VENDOR_USAGES
    parts = [usage_page(PAGE_VR), usage(USAGE_VR_GLOVE), collection(COLLECTION_APPLICATION), report_id(REPORT_ID)]
    parts += [_flexor() for _ in FINGERS]
    parts += [
        usage_page(PAGE_VENDOR),
        _field([v["left_hand"], v["hand_present"], v["wrist_valid"]], lo=0, hi=1, bits=1),
        _padding(5),
        _field([v["wrist_x"], v["wrist_y"], v["wrist_z"]], lo=-POSITION_LIMIT, hi=POSITION_LIMIT, bits=16,
               unit_code=UNIT_CENTIMETRES, exponent=-2),
        _field([v["wrist_roll"], v["wrist_pitch"], v["wrist_yaw"]], lo=-ANGLE_LIMIT, hi=ANGLE_LIMIT, bits=16,
               unit_code=UNIT_DEGREES, exponent=-2),
        end_collection(),
    ]
    return b"".join(parts)


GLOVE_DESCRIPTOR: bytes = build_descriptor()


@dataclass(frozen=True)
class DeviceIdentity:
    """What a virtual device announces (UHID_CREATE2). Defaults: pid.codes' open VID 0x1209."""

    name: str = "glovedrv vision glove"
    vendor: int = 0x1209
    product: int = 0x0001
    version: int = 0x0100
    country: int = 0
