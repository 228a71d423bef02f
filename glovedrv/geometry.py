"""Frames of reference and the wrist-rotation convention (docs/conventions.md).

- Camera frame: OpenCV's (x right, y down, z forward), mm.
- Hand frame: origin at the back-of-hand marker centre, +y toward the middle
  finger, +x across the hand, +z out of the back of the hand.
- Neutral dorsal view: hand +z toward the lens, hand +y along image -y, so the
  hand-to-camera rotation is ``diag(1, -1, -1)``; the wrist's roll / pitch / yaw
  are applied about the hand's own axes in the order yaw (z), pitch (x), roll (y).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Mat3 = npt.NDArray[np.float64]  # (3, 3) rotation
Points = npt.NDArray[np.float64]  # (..., 3) mm

NEUTRAL_HAND_TO_CAMERA: Mat3 = np.diag([1.0, -1.0, -1.0])


def rot_x(a: float) -> Mat3:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> Mat3:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_z(a: float) -> Mat3:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def hand_rotation(rotation_deg: tuple[float, float, float] | npt.ArrayLike) -> Mat3:
    """Hand-to-camera rotation for ``[roll, pitch, yaw]`` in degrees.

    Intrinsic: yaw about hand z, then pitch about the new x, then roll about
    the new y, all relative to the neutral dorsal view.
    """
    roll, pitch, yaw = np.radians(np.asarray(rotation_deg, dtype=float))
    return NEUTRAL_HAND_TO_CAMERA @ rot_z(yaw) @ rot_x(pitch) @ rot_y(roll)


def rotation_to_rpy_deg(r_hand_to_cam: Mat3) -> tuple[float, float, float]:
    """Inverse of :func:`hand_rotation`: ``(roll, pitch, yaw)`` in degrees.

    Pitch is taken in [-90, 90]; at |pitch| = 90 roll and yaw are not unique.
    """
    m = NEUTRAL_HAND_TO_CAMERA.T @ np.asarray(r_hand_to_cam, dtype=float)
    # m = Rz(yaw) Rx(pitch) Ry(roll); m[2,1] = sin(pitch)
    pitch = np.arcsin(np.clip(m[2, 1], -1.0, 1.0))
    yaw = np.arctan2(-m[0, 1], m[1, 1])
    roll = np.arctan2(-m[2, 0], m[2, 2])
    return float(np.degrees(roll)), float(np.degrees(pitch)), float(np.degrees(yaw))


def to_camera(points_hand: Points, r_hand_to_cam: Mat3, t_mm: npt.ArrayLike) -> Points:
    """Hand-frame points ``(..., 3)`` -> camera frame."""
    return np.asarray(points_hand) @ np.asarray(r_hand_to_cam).T + np.asarray(t_mm, dtype=float)


def project(points_cam: Points, fx: float, fy: float, cx: float, cy: float) -> npt.NDArray[np.float64]:
    """Pinhole projection (no distortion) of ``(..., 3)`` camera points -> ``(..., 2)`` pixels."""
    p = np.asarray(points_cam, dtype=float)
    z = p[..., 2]
    return np.stack([fx * p[..., 0] / z + cx, fy * p[..., 1] / z + cy], axis=-1)
