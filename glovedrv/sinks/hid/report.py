"""Pack an :class:`~glovedrv.types.Estimate` into the glove's 64-byte input report, and back.

The layout is the one :mod:`glovedrv.sinks.hid.descriptor` declares (and its
docstring tabulates); the tests check both against hid-tools' independent
descriptor parser. :func:`decode_report` is the reference decoder for consumers
that read the hidraw node (or a ``hid:file:`` stream) directly.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from glovedrv.joints import FINGERS, AnglesDeg, angles_to_dict
from glovedrv.sinks.hid.descriptor import (
    ANGLE_LIMIT,
    ANGLE_SCALE,
    POSITION_LIMIT,
    POSITION_SCALE,
    REPORT_ID,
    REPORT_SIZE,
    SOURCE_CODES,
)
from glovedrv.types import Estimate

# report ID, 5 x (4 x int16 angles, uint8 confidence, uint8 flags), uint8 hand flags, 6 x int16 wrist
REPORT_STRUCT = struct.Struct("<B" + "4hBB" * len(FINGERS) + "B6h")
assert REPORT_STRUCT.size == REPORT_SIZE

_SOURCE_NAMES = {v: k for k, v in SOURCE_CODES.items()}

FLAG_LEFT, FLAG_PRESENT, FLAG_WRIST = 0x01, 0x02, 0x04
_OTHER = SOURCE_CODES["other"]


def source_code(name: str) -> int:
    """4-bit code of an estimate source name (unknown names -> ``other`` = 15)."""
    return SOURCE_CODES.get(name, SOURCE_CODES["other"])


_SCALE = np.array([ANGLE_SCALE] * 20 + [POSITION_SCALE] * 3 + [ANGLE_SCALE] * 3)
_LIMIT = np.array([ANGLE_LIMIT] * 20 + [POSITION_LIMIT] * 3 + [ANGLE_LIMIT] * 3, dtype=float)


def _percent(c: float) -> int:
    return 0 if not c == c else min(max(int(round(c * 100.0)), 0), 100)  # NaN -> 0


def pack_report(est: Estimate) -> bytes:
    """The 64-byte input report (report ID first) for one estimate.

    Angles are clipped to +-180 deg and rounded to 0.01 deg, confidence to whole
    percent, wrist position to 0.1 mm (+-3276.7 mm); non-finite values become 0.
    """
    w = est.wrist
    vals = np.empty(26)
    vals[:20] = np.asarray(est.angles_deg, dtype=float).reshape(20)
    if w is not None:
        vals[20:23] = w.position_mm
        vals[23:] = w.rotation_deg
    else:
        vals[20:] = 0.0
    np.nan_to_num(vals, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
    q = np.clip(np.rint(vals * _SCALE), -_LIMIT, _LIMIT).astype(np.int64).tolist()
    args: list[int] = [REPORT_ID]
    for i, f in enumerate(FINGERS):
        st = est.fingers.get(f)
        if st is None:
            args += [*q[4 * i: 4 * i + 4], 0, 0]
        else:
            flags = (1 if st.visible else 0) | (SOURCE_CODES.get(st.source, _OTHER) << 1)
            args += [*q[4 * i: 4 * i + 4], _percent(float(st.confidence)), flags]
    hand_flags = (FLAG_LEFT if est.hand == "left" else 0) | (FLAG_PRESENT if est.hand_present else 0)
    if w is not None:
        hand_flags |= FLAG_WRIST
    return REPORT_STRUCT.pack(*args, hand_flags, *q[20:])


@dataclass(frozen=True)
class DecodedReport:
    """A report read back: the same units as an Estimate (degrees, mm, 0..1)."""

    hand: str
    hand_present: bool
    angles_deg: AnglesDeg  # (5, 4), 0.01 deg resolution
    visible: tuple[bool, ...]  # (5,) FINGERS order
    confidence: tuple[float, ...]  # (5,) 0..1, 0.01 resolution
    source: tuple[str, ...]  # (5,) source names ("other" for codes glovedrv does not name)
    wrist_position_mm: tuple[float, float, float] | None
    wrist_rotation_deg: tuple[float, float, float] | None

    def to_dict(self) -> dict[str, Any]:
        return {
            "hand": self.hand, "hand_present": self.hand_present,
            "angles_deg": angles_to_dict(self.angles_deg, 2),
            "fingers": {f: {"visible": self.visible[i], "source": self.source[i],
                            "confidence": self.confidence[i]} for i, f in enumerate(FINGERS)},
            "wrist": None if self.wrist_position_mm is None else {
                "position_mm": list(self.wrist_position_mm), "rotation_deg": list(self.wrist_rotation_deg or ())},
        }


def decode_report(data: bytes) -> DecodedReport:
    """Parse one 64-byte report; ``ValueError`` for a wrong size or report ID."""
    if len(data) != REPORT_SIZE:
        raise ValueError(f"glove report must be {REPORT_SIZE} bytes, got {len(data)}")
    v = REPORT_STRUCT.unpack(data)
    if v[0] != REPORT_ID:
        raise ValueError(f"report ID {v[0]} is not the glove report ({REPORT_ID})")
    per = v[1:1 + 6 * len(FINGERS)]
    angles = np.array([per[6 * i: 6 * i + 4] for i in range(len(FINGERS))], dtype=float) / ANGLE_SCALE
    conf = tuple(per[6 * i + 4] / 100.0 for i in range(len(FINGERS)))
    flags = [per[6 * i + 5] for i in range(len(FINGERS))]
    hand_flags = v[1 + 6 * len(FINGERS)]
    w = v[2 + 6 * len(FINGERS):]
    has_wrist = bool(hand_flags & FLAG_WRIST)
    return DecodedReport(
        hand="left" if hand_flags & FLAG_LEFT else "right",
        hand_present=bool(hand_flags & FLAG_PRESENT),
        angles_deg=angles,
        visible=tuple(bool(fl & 1) for fl in flags),
        confidence=conf,
        source=tuple(_SOURCE_NAMES.get((fl >> 1) & 0xF, "other") for fl in flags),
        wrist_position_mm=tuple(x / POSITION_SCALE for x in w[:3]) if has_wrist else None,  # type: ignore[arg-type]
        wrist_rotation_deg=tuple(x / ANGLE_SCALE for x in w[3:]) if has_wrist else None,  # type: ignore[arg-type]
    )
