"""The hand as drawable primitives: angles -> camera-frame joints -> pixel capsules and palm prism.

Everything here is vectorised over a batch of N poses so that the silhouette
fast path and the full renderer share one projection:

- :func:`prepare_angles` turns pose angles (NaN allowed) into the angles that
  are rendered (NaN dip/ip from the synergies, other NaN -> 0, clamped);
- :class:`Lens` is a pinhole camera (profile intrinsics scaled to an image
  size, optional Brown-Conrady distortion applied to projected points);
- :func:`project_scene` gives camera-frame joints, their pixels, the capsule
  radii in pixels and the palm prism's projected faces.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from glovedrv import synergy
from glovedrv.geometry import hand_rotation
from glovedrv.joints import DIP, T_IP
from glovedrv.kinematics import HandGeometry, forward
from glovedrv.limits import JointLimits
from glovedrv.pose import WristPose
from glovedrv.profile.models import CameraProfile, HandProfile

F64 = npt.NDArray[np.float64]

SHIFT = 3  # fractional bits of the sub-pixel coordinates handed to cv2 drawing calls
ONE = 1 << SHIFT
MIN_Z_MM = 5.0  # points nearer than this to the lens plane are not drawn
_CLIP_PX = float(1 << 18)  # keep shifted int32 coordinates far from overflow


@dataclass(frozen=True)
class Lens:
    """Pinhole intrinsics for one image size; ``dist`` = OpenCV (k1, k2, p1, p2, k3) or zeros."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def from_camera(cls, camera: CameraProfile, size: tuple[int, int] | None = None,
                    scale: float = 1.0) -> Lens:
        """The profile's intrinsics scaled to ``size`` = (w, h) (or to ``scale`` x its resolution)."""
        w0, h0 = camera.width, camera.height
        if size is None:
            size = (max(1, round(w0 * scale)), max(1, round(h0 * scale)))
        w, h = int(size[0]), int(size[1])
        if w <= 0 or h <= 0:
            raise ValueError(f"image size must be positive, got {size}")
        sx, sy = w / w0, h / h0
        i = camera.intrinsics
        d = [*camera.distortion, 0.0, 0.0, 0.0, 0.0, 0.0][:5]
        return cls(w, h, i.fx * sx, i.fy * sy, (i.cx + 0.5) * sx - 0.5, (i.cy + 0.5) * sy - 0.5,
                   (float(d[0]), float(d[1]), float(d[2]), float(d[3]), float(d[4])))

    @property
    def size(self) -> tuple[int, int]:
        return (self.width, self.height)

    def project(self, pts_cam: F64) -> F64:
        """(..., 3) camera-frame mm -> (..., 2) pixels (distortion applied if the profile has any)."""
        p = np.asarray(pts_cam, dtype=float)
        z = np.maximum(p[..., 2], 1e-9)
        x = p[..., 0] / z
        y = p[..., 1] / z
        k1, k2, p1, p2, k3 = self.dist
        if k1 or k2 or p1 or p2 or k3:
            r2 = x * x + y * y
            radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
            x, y = (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                    y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)
        return np.stack([self.fx * x + self.cx, self.fy * y + self.cy], axis=-1)


class AnglePrep:
    """Pose angles -> rendered angles, with the profile's limits cached (vectorised)."""

    def __init__(self, hand: HandProfile) -> None:
        self.hand = hand
        self.limits = JointLimits.from_profile(hand)
        self._nan_zero = np.ones((5, 4), dtype=bool)  # joints whose NaN means 0
        self._nan_zero[1:, DIP] = False
        self._nan_zero[0, T_IP] = False

    def __call__(self, angles_deg: npt.ArrayLike) -> F64:
        """(5, 4) or (N, 5, 4) degrees, NaN allowed -> finite clamped angles of the same shape.

        NaN DIP / thumb IP come from the synergies (eq. 2.2, 2.3) of the clamped PIP / MP;
        any other NaN joint is 0. The result is within the limits and eq. 2.1.
        """
        a = np.array(angles_deg, dtype=float, copy=True)
        if a.shape[-2:] != (5, 4):
            raise ValueError(f"angles must have shape (5, 4) or (N, 5, 4), got {a.shape}")
        if np.isinf(a).any():
            raise ValueError("angles must be finite degrees or NaN")
        nan = np.isnan(a)
        if not nan.any():
            return self.limits.clamp(a, "keep")
        a[nan & self._nan_zero] = 0.0
        a = self.limits.clamp(a, "keep")
        a = synergy.fill_synergies(a, self.hand)
        a[np.isnan(a)] = 0.0
        return self.limits.clamp(a, "keep")


@dataclass(frozen=True)
class HandModel:
    """Per-profile constant arrays for drawing."""

    geom: HandGeometry
    seg_radii_mm: F64  # (5, 3) radius of segment k (joint k -> k+1)
    joint_radii_mm: F64  # (5, 4) union radius at each joint point (max of adjacent segments; tip: distal)
    palm_back_mm: F64  # (M, 3) hand frame, back-of-hand face of the palm prism
    palm_front_mm: F64  # (M, 3) hand frame, palm-side face
    palm_mm: F64  # (2M, 3) both faces, back first
    palm_convex: bool
    back_z_mm: float
    thickness_mm: float
    marker_radius_mm: float
    tip_inset_mm: F64  # (5,) distal capsule's cap centre lies this far before the tip point

    @classmethod
    def from_profile(cls, hand: HandProfile) -> HandModel:
        import cv2

        geom = HandGeometry.from_profile(hand)
        seg = np.asarray(geom.radii, dtype=float)
        jr = np.empty((5, 4))
        jr[:, 0] = seg[:, 0]
        jr[:, 1] = np.maximum(seg[:, 0], seg[:, 1])
        jr[:, 2] = np.maximum(seg[:, 1], seg[:, 2])
        jr[:, 3] = seg[:, 2]
        outline = np.asarray(hand.palm.outline_mm, dtype=float)
        bz, th = float(hand.palm.back_z_mm), float(hand.palm.thickness_mm)
        back = np.column_stack([outline, np.full(len(outline), bz)])
        front = np.column_stack([outline, np.full(len(outline), bz - th)])
        convex = bool(cv2.isContourConvex(outline.astype(np.float32)))
        inset = np.minimum(seg[:, 2], 0.9 * geom.lengths[:, 2])
        return cls(geom, seg, jr, back, front, np.concatenate([back, front]), convex, bz, th,
                   float(hand.markers.tips.radius_mm), inset)


@dataclass(frozen=True)
class ProjectedScene:
    """A batch of N projected hands (camera frame, pixels of one :class:`Lens`)."""

    angles_deg: F64  # (N, 5, 4) as rendered
    rot: F64  # (N, 3, 3) hand -> camera
    pos_mm: F64  # (N, 3) hand origin in the camera frame
    joints_hand_mm: F64  # (N, 5, 4, 3)
    joints_cam_mm: F64  # (N, 5, 4, 3)
    joints_px: F64  # (N, 5, 4, 2)
    draw_cam_mm: F64  # (N, 5, 4, 3) capsule chain as drawn: the joints, but [..., 3] = centre of the fingertip cap
    draw_px: F64  # (N, 5, 4, 2) the same in pixels
    seg_r0_px: F64  # (N, 5, 3) segment radius at its start joint
    seg_r1_px: F64  # (N, 5, 3) segment radius at its end joint
    joint_r_px: F64  # (N, 5, 4) union radius at each joint
    marker_r_px: F64  # (N, 5) tip marker radius
    palm_back_px: F64  # (N, M, 2)
    palm_front_px: F64  # (N, M, 2)
    palm_back_z: F64  # (N, M) camera depth of the back face's vertices
    palm_front_z: F64  # (N, M)
    camera_in_hand_z: F64  # (N,) camera centre's z in the hand frame (> back_z: the back faces the camera)


def wrist_arrays(wrists: Sequence[WristPose] | WristPose, n: int) -> tuple[F64, F64]:
    """(N, 3, 3) rotations and (N, 3) positions from one or N wrist poses."""
    if isinstance(wrists, WristPose):
        wrists = [wrists] * n
    if len(wrists) != n:
        raise ValueError(f"got {len(wrists)} wrist poses for {n} angle sets")
    rot = np.empty((n, 3, 3))
    pos = np.empty((n, 3))
    for i, w in enumerate(wrists):
        rot[i] = _rotation(tuple(float(v) for v in w.rotation_deg))  # type: ignore[arg-type]
        pos[i] = w.position_mm
    return rot, pos


@functools.lru_cache(maxsize=4096)
def _rotation(rotation_deg: tuple[float, float, float]) -> F64:
    r = hand_rotation(rotation_deg)
    r.setflags(write=False)
    return r


def project_scene(model: HandModel, angles: F64, rot: F64, pos: F64, lens: Lens) -> ProjectedScene:
    """Project N rendered poses. ``angles`` (N, 5, 4) already prepared; ``rot`` (N, 3, 3); ``pos`` (N, 3)."""
    n, m = angles.shape[0], model.palm_back_mm.shape[0]
    jh = forward(angles, model.geom)  # (N, 5, 4, 3)
    # the tip point is the fingertip's skin end: the distal capsule's cap is centred one radius short of it
    d = jh[:, :, 3] - jh[:, :, 2]
    d /= np.maximum(np.sqrt((d * d).sum(axis=-1, keepdims=True)), 1e-9)
    cap = jh[:, :, 3] - d * model.tip_inset_mm[:, None]
    pts = np.concatenate([jh.reshape(n, 20, 3), cap, np.broadcast_to(model.palm_mm, (n, 2 * m, 3))], axis=1)
    cam = np.matmul(pts, rot.transpose(0, 2, 1)) + pos[:, None, :]
    px = lens.project(cam)
    jc = cam[:, :20].reshape(n, 5, 4, 3)
    jpx = px[:, :20].reshape(n, 5, 4, 2)
    dc, dpx = jc.copy(), jpx.copy()
    dc[:, :, 3], dpx[:, :, 3] = cam[:, 20:25], px[:, 20:25]
    z = np.maximum(dc[..., 2], MIN_Z_MM)
    f = lens.fx
    r0 = f * model.seg_radii_mm / z[..., :3]
    r1 = f * model.seg_radii_mm / z[..., 1:]
    jr = f * model.joint_radii_mm / z
    mr = f * model.marker_radius_mm / np.maximum(jc[..., 3, 2], MIN_Z_MM)
    cam_in_hand_z = -np.einsum("ni,ni->n", rot[:, :, 2], pos)  # z row of R^T (0 - t)
    o = 25
    return ProjectedScene(angles, rot, pos, jh, jc, jpx, dc, dpx, r0, r1, jr, mr,
                          px[:, o:o + m], px[:, o + m:], cam[:, o:o + m, 2], cam[:, o + m:, 2], cam_in_hand_z)


def to_fixed(px: npt.ArrayLike) -> npt.NDArray[np.int32]:
    """Pixel coordinates / radii -> int32 in 1/2^SHIFT pixel units (cv2 ``shift`` argument)."""
    a = np.clip(np.asarray(px, dtype=float), -_CLIP_PX, _CLIP_PX)
    return np.rint(a * ONE).astype(np.int32)


def capsule_quads(p0: F64, p1: F64, r0: F64, r1: F64) -> F64:
    """Side quads of projected capsules: (..., 2) ends, (...) radii -> (..., 4, 2) pixels.

    The quad joins the two end discs along the perpendicular to the axis (exact for
    equal radii, a close fit for the small taper of a phalanx).
    """
    d = p1 - p0
    ln = np.hypot(d[..., 0], d[..., 1])
    safe = np.where(ln > 1e-9, ln, 1.0)
    nx = np.where(ln > 1e-9, -d[..., 1] / safe, 0.0)
    ny = np.where(ln > 1e-9, d[..., 0] / safe, 1.0)
    nrm = np.stack([nx, ny], axis=-1)
    return np.stack([p0 + nrm * r0[..., None], p1 + nrm * r1[..., None],
                     p1 - nrm * r1[..., None], p0 - nrm * r0[..., None]], axis=-2)
