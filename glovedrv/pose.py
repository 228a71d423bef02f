"""Poses (angles + wrist) as value types, and the pose file format (docs/conventions.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from glovedrv.errors import ProfileError, short_repr
from glovedrv.geometry import hand_rotation
from glovedrv.joints import FINGERS, JOINTS, AnglesDeg, angles_from_mapping, angles_to_dict


@dataclass(frozen=True)
class WristPose:
    """Where the hand frame sits relative to the camera."""

    position_mm: tuple[float, float, float] = (0.0, 0.0, 350.0)  # hand origin in the camera frame
    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw from the neutral dorsal view

    def rotation_matrix(self) -> np.ndarray:
        """(3, 3) hand-to-camera rotation."""
        return hand_rotation(self.rotation_deg)

    def to_dict(self, ndigits: int = 3) -> dict[str, list[float]]:
        return {
            "position_mm": [round(float(v), ndigits) for v in self.position_mm],
            "rotation_deg": [round(float(v), ndigits) for v in self.rotation_deg],
        }


@dataclass(frozen=True)
class Pose:
    """A hand pose: ``angles_deg`` (5, 4) degrees in joint order (NaN = take from synergy)."""

    angles_deg: AnglesDeg
    wrist: WristPose = field(default_factory=WristPose)
    hand: str = "right"

    def to_dict(self, ndigits: int = 3) -> dict[str, Any]:
        return {"hand": self.hand, "angles_deg": angles_to_dict(self.angles_deg, ndigits),
                "wrist": self.wrist.to_dict(ndigits)}


def finite_number(v: int | float) -> bool:
    """True for a finite int or float that fits a float (Python ints can be of any size)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _vec3(v: Any, path: str, key: str) -> tuple[float, float, float]:
    if (not isinstance(v, (list, tuple)) or len(v) != 3
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
        raise ProfileError("must be a list of three numbers", path=path, key=key)
    if not all(finite_number(x) for x in v):
        raise ProfileError("must be finite numbers", path=path, key=key)
    return tuple(float(x) for x in v)  # type: ignore[return-value]


def wrist_from_dict(data: Any, path: str = "<pose>", key: str = "wrist") -> WristPose:
    if data is None:
        return WristPose()
    if not isinstance(data, dict):
        raise ProfileError("must be a mapping with position_mm and rotation_deg", path=path, key=key)
    unknown = set(data) - {"position_mm", "rotation_deg"}
    if unknown:
        raise ProfileError("unknown key (expected position_mm, rotation_deg)", path=path,
                           key=f"{key}.{sorted(unknown)[0]}")
    pos = _vec3(data.get("position_mm", [0, 0, 350]), path, f"{key}.position_mm")
    if pos[2] <= 0:
        raise ProfileError("z must be > 0 (the hand must be in front of the camera)", path=path,
                           key=f"{key}.position_mm")
    rot = _vec3(data.get("rotation_deg", [0, 0, 0]), path, f"{key}.rotation_deg")
    return WristPose(pos, rot)


def angles_from_dict(data: Any, path: str = "<pose>", key: str = "angles_deg") -> AnglesDeg:
    """Parse ``angles_deg``; unknown fingers/joints and non-numbers are errors; absent joints are NaN
    (``dip``/``ip`` then come from the synergies, other joints default to 0 when rendering)."""
    if not isinstance(data, dict):
        raise ProfileError("must be a mapping finger -> {joint: degrees}", path=path, key=key)
    for f, joints in data.items():
        if f not in FINGERS:
            raise ProfileError(f"unknown finger (expected one of {', '.join(FINGERS)})", path=path, key=f"{key}.{f}")
        if not isinstance(joints, dict):
            raise ProfileError("must be a mapping joint -> degrees", path=path, key=f"{key}.{f}")
        for j, v in joints.items():
            if j not in JOINTS[f]:
                raise ProfileError(f"unknown joint (expected one of {', '.join(JOINTS[f])})", path=path,
                                   key=f"{key}.{f}.{j}")
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not finite_number(v):
                raise ProfileError(f"must be a finite number of degrees (got {short_repr(v)})", path=path,
                                   key=f"{key}.{f}.{j}")
    return angles_from_mapping(data)


def pose_from_dict(data: Any, path: str = "<pose>") -> Pose:
    if not isinstance(data, dict):
        raise ProfileError("a pose must be a mapping with angles_deg (and optionally hand, wrist)", path=path)
    unknown = set(data) - {"hand", "angles_deg", "wrist"}
    if unknown:
        raise ProfileError("unknown key (expected hand, angles_deg, wrist)", path=path, key=sorted(unknown)[0])
    hand = data.get("hand", "right")
    if hand not in ("right", "left"):
        raise ProfileError(f"must be 'right' or 'left' (got {hand!r})", path=path, key="hand")
    angles = angles_from_dict(data.get("angles_deg", {}), path)
    return Pose(angles, wrist_from_dict(data.get("wrist"), path), hand)


def load_pose(path: str | Path) -> Pose:
    from glovedrv.profile.io import read_yaml

    return pose_from_dict(read_yaml(path), str(path))
