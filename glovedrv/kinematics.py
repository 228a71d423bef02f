"""Forward kinematics of the hand model (docs/method.md §1-3), vectorised over poses.

Modified Denavit-Hartenberg (Craig): ``T_{i-1,i} = RotX(alpha_{i-1}) TransX(a_{i-1})
RotZ(theta_i) TransZ(d_i)``; all d are 0 in the thesis's tables.

Long fingers (Table 2.3), rows (alpha, a, theta)::

    1: 180 deg, 0,   mp_abd - 90 deg
    2: -90 deg, 0,   mp_flex
    3:   0,     L3,  pip
    4:   0,     L2,  dip
    5:   0,     L1,  0            (fingertip)

Thumb (Table 2.4, rows 1 and 2 carrying the joints that make the chain agree
with the closed form eq. 2.5 -- see docs/kinematics.md)::

    1:  90 deg, 0,   cm_radial
    2:  90 deg, 0,   cm_palmar - 90 deg
    3: -90 deg, L03, mp
    4:   0,     L02, ip
    5:   0,     L01, 0            (thumb tip)

In each finger's base frame the straight finger lies along +y, flexion turns
it toward +z (the palm side) and, for long fingers, positive ``mp_abd`` toward
+x (the thumb side). The profile places each base frame in the hand frame by
``base_mm`` and ``base_splay_deg``; a left hand is the mirror image (x -> -x).

What is here: :func:`forward` (every joint of many hands, hand frame) and its per-frame fast paths
(:func:`finger_points`, :class:`HandFk`; several long fingers' candidates at once: :func:`flexion_plane`,
:func:`flexion_plane_axes`, :func:`long_finger_points`), the generic chains they are tested against
(:func:`forward_reference`), the thesis's closed forms (eq. 2.4, 2.5), and one chain in its own base
frame for the inverse kinematics (:func:`plane_tip`, :func:`finger_tip_base`, :func:`thumb_tip_base`,
:func:`thumb_frames`; :mod:`glovedrv.ik`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from glovedrv.joints import CM_PALMAR, CM_RADIAL, DIP, FINGERS, MP_ABD, MP_FLEX, PIP, T_IP, T_MP, AnglesDeg
from glovedrv.profile.models import HandProfile

Arr = npt.NDArray[np.float64]

JointsMm = npt.NDArray[np.float64]  # (N, 5, 4, 3), hand frame, mm: per finger base, 2nd, 3rd joint, tip

_FINGER_ALPHA = np.radians([180.0, -90.0, 0.0, 0.0, 0.0])
_THUMB_ALPHA = np.radians([90.0, 90.0, -90.0, 0.0, 0.0])

JOINT_POINT_NAMES: dict[str, tuple[str, str, str, str]] = {
    f: (("cm", "mp", "ip", "tip") if f == "thumb" else ("mp", "pip", "dip", "tip")) for f in FINGERS
}


def _rot_x_const(alpha: float) -> npt.NDArray[np.float64]:
    c, s = np.cos(alpha), np.sin(alpha)
    m = np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
    m[np.abs(m) < 1e-15] = 0.0
    return m


@dataclass(frozen=True)
class HandGeometry:
    """Arrays derived once from a profile for fast FK (right-hand canonical form)."""

    lengths: npt.NDArray[np.float64]  # (5, 3): per finger [L3, L2, L1] (thumb: L03, L02, L01)
    radii: npt.NDArray[np.float64]  # (5, 3), same order
    base_pos: npt.NDArray[np.float64]  # (5, 3) canonical (right-hand) hand frame
    base_rot: npt.NDArray[np.float64]  # (5, 3, 3) base-frame -> hand-frame rotation
    mirror: bool  # left hand: mirror x of every output point

    @classmethod
    def from_profile(cls, prof: HandProfile) -> HandGeometry:
        lengths = np.zeros((5, 3))
        radii = np.zeros((5, 3))
        pos = np.zeros((5, 3))
        rot = np.zeros((5, 3, 3))
        mirror = prof.hand == "left"
        for i, f in enumerate(FINGERS):
            g = getattr(prof.fingers, f)
            if f == "thumb":
                lengths[i] = [g.lengths_mm.metacarpal, g.lengths_mm.proximal, g.lengths_mm.distal]
                radii[i] = [g.radii_mm.metacarpal, g.radii_mm.proximal, g.radii_mm.distal]
            else:
                lengths[i] = [g.lengths_mm.proximal, g.lengths_mm.middle, g.lengths_mm.distal]
                radii[i] = [g.radii_mm.proximal, g.radii_mm.middle, g.radii_mm.distal]
            p = np.asarray(g.base_mm, dtype=float)
            if mirror:
                p = p * [-1.0, 1.0, 1.0]
            pos[i] = p
            s = np.radians(g.base_splay_deg)
            y_b = np.array([-np.sin(s), np.cos(s), 0.0])  # rest direction, tilted toward the thumb (-x)
            if f == "thumb":
                x_b = np.array([0.0, 0.0, -1.0])  # palmar
                z_b = np.cross(x_b, y_b)  # across the palm, toward the fingers
            else:
                z_b = np.array([0.0, 0.0, -1.0])  # flexion toward the palm
                x_b = np.cross(y_b, z_b)  # abduction toward the thumb
            rot[i] = np.stack([x_b, y_b, z_b], axis=1)
        return cls(lengths, radii, pos, rot, mirror)


def _chain(alpha: npt.NDArray[np.float64], a: npt.NDArray[np.float64],
           theta: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Origins of frames 0..5 of a batch of modified-DH chains: (..., 6, 3), frame 0 (base) first."""
    return _chain_frames(alpha, a, theta)[0]


def _chain_frames(alpha: npt.NDArray[np.float64], a: npt.NDArray[np.float64],
                  theta: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Origins of frames 0..5 and z axes of frames 1..5 of a batch of modified-DH chains.

    ``alpha``: (5,) radians; ``a``: (..., 5) mm; ``theta``: (..., 5) radians.
    Returns (..., 6, 3) origins -- frame 0 (base), then frames 1..5 -- and (..., 5, 3) joint axes.
    """
    batch = theta.shape[:-1]
    rmat = np.broadcast_to(np.eye(3), (*batch, 3, 3)).copy()
    p = np.zeros((*batch, 3))
    out = np.empty((*batch, 6, 3))
    axes = np.empty((*batch, 5, 3))
    out[..., 0, :] = 0.0
    c_all, s_all = np.cos(theta), np.sin(theta)
    for i in range(5):
        # translation a_{i-1} along the previous frame's x (RotX leaves x unchanged)
        if np.any(a[..., i] != 0):
            p = p + rmat[..., :, 0] * a[..., i, None]
        if alpha[i] != 0.0:
            rmat = rmat @ _rot_x_const(alpha[i])
        c, s = c_all[..., i, None], s_all[..., i, None]
        col0 = rmat[..., :, 0] * c + rmat[..., :, 1] * s
        col1 = rmat[..., :, 1] * c - rmat[..., :, 0] * s
        rmat = np.stack([col0, col1, rmat[..., :, 2]], axis=-1)
        out[..., i + 1, :] = p
        axes[..., i, :] = rmat[..., :, 2]
    return out, axes


def dh_finger_tips_base(angles: npt.NDArray[np.float64], lengths: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Long-finger chains in their base frames.

    ``angles``: (..., 4) degrees [mp_flex, mp_abd, pip, dip]; ``lengths``: (..., 3) [L3, L2, L1].
    Returns (..., 4, 3): MP, PIP, DIP, tip in the base frame.
    """
    t = np.radians(angles)
    zeros = np.zeros(t.shape[:-1])
    theta = np.stack([t[..., MP_ABD] - np.pi / 2, t[..., MP_FLEX], t[..., PIP], t[..., DIP], zeros], axis=-1)
    lengths = np.broadcast_to(lengths, (*t.shape[:-1], 3))
    a = np.stack([zeros, zeros, lengths[..., 0], lengths[..., 1], lengths[..., 2]], axis=-1)
    o = _chain(_FINGER_ALPHA, a, theta)
    return o[..., [0, 3, 4, 5], :]


def _thumb_dh(angles: npt.NDArray[np.float64], lengths: npt.NDArray[np.float64]
              ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The thumb rows of Table 2.4: (a, theta), each (..., 5), for (..., 4) degrees and (..., 3) lengths."""
    t = np.radians(angles)
    zeros = np.zeros(t.shape[:-1])
    theta = np.stack([t[..., CM_RADIAL], t[..., CM_PALMAR] - np.pi / 2, t[..., T_MP], t[..., T_IP], zeros], axis=-1)
    lengths = np.broadcast_to(lengths, (*t.shape[:-1], 3))
    return np.stack([zeros, zeros, lengths[..., 0], lengths[..., 1], lengths[..., 2]], axis=-1), theta


def dh_thumb_base(angles: npt.NDArray[np.float64], lengths: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Thumb chain in its base frame: (..., 4) degrees [cm_palmar, cm_radial, mp, ip] -> (..., 4, 3) CM, MP, IP, tip."""
    a, theta = _thumb_dh(angles, lengths)
    o = _chain(_THUMB_ALPHA, a, theta)
    return o[..., [0, 3, 4, 5], :]


FK_CHUNK = 4096  # poses per block: keeps the temporaries in cache (memory traffic dominates FK)


def forward(angles_deg: AnglesDeg, geom: HandGeometry, out: JointsMm | None = None,
            dtype: type = np.float64) -> JointsMm:
    """Every joint and fingertip in the hand frame (fast path of the DH chains).

    ``angles_deg``: (5, 4) or (N, 5, 4). Returns (5, 4, 3) or (N, 5, 4, 3): per
    finger its base joint (MP / thumb CM), the next two joints, and the tip.
    ``out`` may be a preallocated (N, 5, 4, 3) array to fill. ``dtype=np.float32``
    computes in single precision (about 10x faster trigonometry; error < 1e-3 mm),
    meant for bulk rendering and table generation; the default is exact float64.

    Long fingers: rows 1-2 (RotX(180) RotZ(abd - 90) RotX(-90)) map the plane
    point (u, v) of rows 3-5 to (sin(abd) u, cos(abd) u, v) in the base frame.
    Thumb: rows 1-2 and row 3's RotX(-90) map the plane point (u, v), measured
    along the metacarpal (u) and toward its flexion side (v), to u x2 + v m2
    with x2 = (cos r sin p, cos p, sin r sin p), m2 = (-sin r, 0, cos r).
    Both agree with :func:`forward_reference` (the generic matrix product) to
    1e-12 mm; tests check it.
    """
    a = np.asarray(angles_deg, dtype=dtype)
    single = a.ndim == 2
    if single:
        a = a[None]
    if a.ndim != 3 or a.shape[1:] != (5, 4):
        raise ValueError(f"angles must have shape (N, 5, 4) or (5, 4), got {np.shape(angles_deg)}")
    n = a.shape[0]
    if out is None:
        out = np.empty((n, 5, 4, 3), dtype=dtype)
    elif out.shape != (n, 5, 4, 3):
        raise ValueError(f"out must have shape {(n, 5, 4, 3)}, got {out.shape}")
    for s in range(0, n, FK_CHUNK):
        _forward_block(a[s:s + FK_CHUNK], geom, out[s:s + FK_CHUNK])
    if geom.mirror:
        out[..., 0] *= -1.0
    return out[0] if single else out


def _forward_block(a: npt.NDArray[np.float64], geom: HandGeometry, pts: npt.NDArray[np.float64]) -> None:
    n = a.shape[0]
    dt = a.dtype
    t = np.radians(a)
    lf = geom.lengths.astype(dt)
    rb = geom.base_rot.astype(dt)  # (5, 3, 3): columns are the base frame's axes in the hand frame
    base = geom.base_pos.astype(dt)
    # plane angles: long fingers mp, mp + pip, mp + pip + dip; thumb 0, mp, mp + ip
    ang = np.empty((n, 5, 3), dtype=dt)
    ang[:, 1:, 0] = t[:, 1:, MP_FLEX]
    ang[:, 1:, 1] = ang[:, 1:, 0] + t[:, 1:, PIP]
    ang[:, 1:, 2] = ang[:, 1:, 1] + t[:, 1:, DIP]
    ang[:, 0, 0] = 0.0
    ang[:, 0, 1] = t[:, 0, T_MP]
    ang[:, 0, 2] = ang[:, 0, 1] + t[:, 0, T_IP]
    u = np.cumsum(lf * np.cos(ang), axis=2)  # (n, 5, 3): 2nd joint, 3rd joint, tip
    v = np.cumsum(lf * np.sin(ang), axis=2)
    du = np.empty((n, 5, 3), dtype=dt)  # hand-frame direction of the plane's u axis
    dv = np.empty((n, 5, 3), dtype=dt)
    ab = t[:, 1:, MP_ABD, None]
    du[:, 1:] = np.sin(ab) * rb[1:, :, 0] + np.cos(ab) * rb[1:, :, 1]
    dv[:, 1:] = rb[1:, :, 2]
    r, p = t[:, 0, CM_RADIAL, None], t[:, 0, CM_PALMAR, None]
    cr, sr, sp = np.cos(r), np.sin(r), np.sin(p)
    du[:, 0] = cr * sp * rb[0, :, 0] + np.cos(p) * rb[0, :, 1] + sr * sp * rb[0, :, 2]
    dv[:, 0] = cr * rb[0, :, 2] - sr * rb[0, :, 0]
    pts[:, :, 0, :] = base
    for k in range(3):  # per coordinate: (n, 5, 3) products, no 4-D temporaries
        comp = u * du[:, :, k, None]
        comp += v * dv[:, :, k, None]
        comp += base[:, k, None]
        pts[:, :, 1:, k] = comp


def forward_reference(angles_deg: AnglesDeg, geom: HandGeometry) -> JointsMm:
    """:func:`forward` through the generic modified-DH matrix product (slow; for tests)."""
    a = np.asarray(angles_deg, dtype=float)
    single = a.ndim == 2
    if single:
        a = a[None]
    pts = np.empty((a.shape[0], 5, 4, 3))
    pts[:, 0] = dh_thumb_base(a[:, 0], geom.lengths[0])
    pts[:, 1:] = dh_finger_tips_base(a[:, 1:], geom.lengths[1:])
    pts = np.einsum("fij,nfkj->nfki", geom.base_rot, pts) + geom.base_pos[None, :, None, :]
    if geom.mirror:
        pts[..., 0] *= -1.0
    return pts[0] if single else pts


# ---------------------------------------------------------------- closed forms

def closed_form_finger_tip(mp_flex: npt.ArrayLike, mp_abd: npt.ArrayLike, pip: npt.ArrayLike,
                           lengths: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """eq. 2.4: fingertip relative to the MP joint (base frame), with DIP = 2/3 PIP."""
    t3, t4, t2 = (np.radians(np.asarray(v, dtype=float)) for v in (mp_flex, mp_abd, pip))
    l3, l2, l1 = np.moveaxis(np.asarray(lengths, dtype=float), -1, 0)
    r = l1 * np.cos(t3 + 5 / 3 * t2) + l2 * np.cos(t3 + t2) + l3 * np.cos(t3)
    z = l1 * np.sin(t3 + 5 / 3 * t2) + l2 * np.sin(t3 + t2) + l3 * np.sin(t3)
    return np.stack([np.sin(t4) * r, np.cos(t4) * r, z], axis=-1)


def closed_form_thumb_tip(cm_palmar: npt.ArrayLike, cm_radial: npt.ArrayLike, mp: npt.ArrayLike,
                          lengths: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """eq. 2.5: thumb tip relative to the CM joint (base frame), with IP = 4/3 MP."""
    t3, t4, t2 = (np.radians(np.asarray(v, dtype=float)) for v in (cm_palmar, cm_radial, mp))
    l3, l2, l1 = np.moveaxis(np.asarray(lengths, dtype=float), -1, 0)
    c4, s4, s3, c3 = np.cos(t4), np.sin(t4), np.sin(t3), np.cos(t3)
    a7 = 7 / 3 * t2
    x = (l1 * (c4 * s3 * np.cos(a7) - s4 * np.sin(a7)) + l2 * (c4 * s3 * np.cos(t2) - s4 * np.sin(t2))
         + l3 * c4 * s3)
    y = (l1 * np.cos(a7) + l2 * np.cos(t2) + l3) * c3
    z = (l1 * (s4 * s3 * np.cos(a7) + c4 * np.sin(a7)) + l2 * (s4 * s3 * np.cos(t2) + c4 * np.sin(t2))
         + l3 * s4 * s3)
    return np.stack([x, y, z], axis=-1)


# ---------------------------------------------------------------- one finger in its base frame (the IK's)

def segment_lengths(lengths: Arr) -> tuple[Arr, Arr, Arr]:
    """[L3, L2, L1] of (..., 3) lengths, or of (F, 3, 1) lengths (broadcasting over a trailing axis)."""
    if lengths.ndim == 3:
        return lengths[:, 0], lengths[:, 1], lengths[:, 2]
    return lengths[..., 0], lengths[..., 1], lengths[..., 2]


def plane_tip(m: Arr, p: Arr, d: Arr, lengths: Arr) -> tuple[Arr, Arr]:
    """A three-link chain's tip in its flexion plane for joint angles ``m``, ``p``, ``d`` (radians): u along
    the straight chain, v toward the palm. Long fingers: MP, PIP, DIP; the thumb: 0, MP, IP."""
    l3, l2, l1 = segment_lengths(lengths)
    a2, a3 = m + p, m + p + d
    return (l3 * np.cos(m) + l2 * np.cos(a2) + l1 * np.cos(a3),
            l3 * np.sin(m) + l2 * np.sin(a2) + l1 * np.sin(a3))


def finger_tip_base(angles_deg: Arr, lengths: Arr) -> Arr:
    """Long-finger tip (..., 3) in its base frame for (..., 4) [mp_flex, mp_abd, pip, dip] degrees, lengths (..., 3)."""
    t = np.radians(angles_deg)
    u, v = plane_tip(t[..., MP_FLEX], t[..., PIP], t[..., DIP], lengths)
    ab = t[..., MP_ABD]
    return np.stack([np.sin(ab) * u, np.cos(ab) * u, v], axis=-1)


def thumb_tip_base(angles_deg: Arr, lengths: Arr) -> Arr:
    """Thumb tip (..., 3) in the thumb base frame for (..., 4) degrees; lengths [L03, L02, L01]."""
    t = np.radians(angles_deg)
    cm, r, mp, ip = t[..., CM_PALMAR], t[..., CM_RADIAL], t[..., T_MP], t[..., T_IP]
    l3, l2, l1 = lengths[0], lengths[1], lengths[2]
    u = l3 + l2 * np.cos(mp) + l1 * np.cos(mp + ip)
    v = l2 * np.sin(mp) + l1 * np.sin(mp + ip)
    cr, sr, sp = np.cos(r), np.sin(r), np.sin(cm)
    return np.stack([u * cr * sp - v * sr, u * np.cos(cm), u * sr * sp + v * cr], axis=-1)


def thumb_frames(angles_deg: Arr, lengths: Arr) -> tuple[Arr, Arr]:
    """Joint origins and axes (..., 5, 3) in the thumb's base frame: CM radial, CM palmar, MP, IP, tip
    (the chain of :func:`dh_thumb_base`; the thumb's CCD turns about these axes). axes[..., 4] is unused."""
    a, theta = _thumb_dh(np.asarray(angles_deg, dtype=float), np.asarray(lengths, dtype=float))
    origins, axes = _chain_frames(_THUMB_ALPHA, a, theta)
    return origins[..., 1:, :], axes


# ---------------------------------------------------------------- per-frame fast paths (tests compare them)

def finger_points(geom: HandGeometry, row: int, angles_deg: Arr) -> Arr:
    """One finger's joints for many poses: (k, 4) degrees -> (k, 4, 3) hand frame mm (base, 2nd, 3rd, tip).

    The same fast path as :func:`forward` restricted to one row (tests check they
    agree), so trying many candidate poses of one finger does not pay for the whole hand.
    """
    t = np.radians(np.atleast_2d(np.asarray(angles_deg, dtype=float)))
    rb = geom.base_rot[row]
    ang = np.empty((t.shape[0], 3))
    if row == 0:
        ang[:, 0] = 0.0
        ang[:, 1] = t[:, 2]
        ang[:, 2] = t[:, 2] + t[:, 3]
        r, p = t[:, 1:2], t[:, 0:1]
        cr, sr, sp = np.cos(r), np.sin(r), np.sin(p)
        du = cr * sp * rb[:, 0] + np.cos(p) * rb[:, 1] + sr * sp * rb[:, 2]
        dv = cr * rb[:, 2] - sr * rb[:, 0]
    else:
        ang[:, 0] = t[:, MP_FLEX]
        ang[:, 1] = ang[:, 0] + t[:, 2]
        ang[:, 2] = ang[:, 1] + t[:, 3]
        ab = t[:, MP_ABD, None]
        du = np.sin(ab) * rb[:, 0] + np.cos(ab) * rb[:, 1]
        dv = np.broadcast_to(rb[:, 2], du.shape)
    lf = geom.lengths[row]
    u = np.cumsum(lf * np.cos(ang), axis=1)
    v = np.cumsum(lf * np.sin(ang), axis=1)
    pts = np.empty((t.shape[0], 4, 3))
    pts[:, 0] = geom.base_pos[row]
    pts[:, 1:] = geom.base_pos[row] + u[..., None] * du[:, None, :] + v[..., None] * dv[:, None, :]
    if geom.mirror:
        pts[..., 0] *= -1.0
    return pts


def flexion_plane(lengths: Arr, angles_deg: Arr, midpoints: bool = False) -> tuple[Arr, Arr]:
    """Long fingers' joints in their flexion planes: (..., 4) angles [mp_flex, mp_abd, pip, dip] degrees and
    (..., 3) segment lengths (broadcast against them) -> (u, v), each (..., 3): the PIP, DIP and tip, mm along
    the finger's rest direction and toward the palm (abduction turns that plane about the base:
    :func:`flexion_plane_axes`). ``midpoints``: (..., 7) -- every joint from the base, then the three segments'
    midpoints. Candidates whose abduction alone changes share these (the many-candidate searches)."""
    t = np.radians(np.asarray(angles_deg, dtype=float))
    ang = np.cumsum(t[..., [0, 2, 3]], axis=-1)  # (..., 3) mp, mp+pip, mp+pip+dip
    u, v = np.cumsum(lengths * np.cos(ang), axis=-1), np.cumsum(lengths * np.sin(ang), axis=-1)
    if not midpoints:
        return u, v
    z = np.zeros((*u.shape[:-1], 1))
    u, v = np.concatenate([z, u], axis=-1), np.concatenate([z, v], axis=-1)
    return (np.concatenate([u, 0.5 * (u[..., :3] + u[..., 1:])], axis=-1),
            np.concatenate([v, 0.5 * (v[..., :3] + v[..., 1:])], axis=-1))


def flexion_plane_axes(base_rot: Arr, abd_deg: Arr) -> tuple[Arr, Arr]:
    """MP abduction (R, n) degrees of R long fingers with base rotations ``base_rot`` (R, 3, 3) -> the axes
    (du, dv) of their flexion planes in the hand frame (before a left hand's mirroring), each (R, n, 3): a point
    (u, v) of :func:`flexion_plane` lies at base + u du + v dv."""
    ab = np.radians(np.asarray(abd_deg, dtype=float))[..., None]
    du = np.sin(ab) * base_rot[:, None, :, 0] + np.cos(ab) * base_rot[:, None, :, 1]
    return du, np.broadcast_to(base_rot[:, None, :, 2], du.shape)


def long_finger_points(geom: HandGeometry, rows: Sequence[int], angles_deg: Arr) -> Arr:
    """(R, n, 4) angles of long fingers ``rows`` -> (R, n, 4, 3) hand-frame joints (base, PIP, DIP, tip), mm:
    :func:`finger_points` of several long fingers at once, from :func:`flexion_plane` and
    :func:`flexion_plane_axes`."""
    t = np.asarray(angles_deg, dtype=float)
    r = np.asarray(rows)
    u, v = flexion_plane(np.asarray(geom.lengths, dtype=float)[r][:, None, :], t)
    du, dv = flexion_plane_axes(np.asarray(geom.base_rot, dtype=float)[r], t[..., 1])
    base = np.asarray(geom.base_pos, dtype=float)[r][:, None, None, :]
    pts = np.empty((*t.shape[:2], 4, 3))
    pts[:, :, 0] = base[:, :, 0]
    pts[:, :, 1:] = base + u[..., None] * du[:, :, None, :] + v[..., None] * dv[:, :, None, :]
    return pts * np.array([-1.0 if geom.mirror else 1.0, 1.0, 1.0])


class HandFk:
    """:func:`forward` of one (5, 4) hand with fewer numpy calls (the shadow test runs it
    per frame): the same arithmetic in the same order, so the same points (tests compare them)."""

    def __init__(self, geom: HandGeometry) -> None:
        self.geom = geom
        m = np.zeros((5, 4, 3))  # plane angles = t @ m per row
        m[1:, MP_FLEX, :] = 1.0
        m[1:, 2, 1:] = 1.0  # + pip
        m[1:, 3, 2] = 1.0  # + dip
        m[0, 2, 1:] = 1.0  # thumb: 0, mp, mp + ip
        m[0, 3, 2] = 1.0
        self._m = m
        self._lf = geom.lengths
        rb = geom.base_rot
        self._r0, self._r1, self._r2 = rb[:, :, 0], rb[:, :, 1], rb[:, :, 2]  # (5, 3) base axes in the hand frame
        self._base = geom.base_pos

    def hand(self, angles_deg: Arr) -> Arr:
        """(5, 4) degrees -> (5, 4, 3) hand frame mm, as ``forward(angles_deg, geom)``."""
        t = np.radians(angles_deg)
        ang = np.einsum("rj,rjk->rk", t, self._m)
        lf = self._lf
        u = np.cumsum(lf * np.cos(ang), axis=1)
        v = np.cumsum(lf * np.sin(ang), axis=1)
        s2, c2 = np.sin(t[:, :2]).tolist(), np.cos(t[:, :2]).tolist()
        sp, cp, sr, cr = s2[0][0], c2[0][0], s2[0][1], c2[0][1]
        cu = np.array([[cr * sp, cp, sr * sp]] + [[s2[r][1], c2[r][1], 0.0] for r in range(1, 5)])
        cv = np.array([[-sr, cr]] + [[0.0, 1.0]] * 4)
        du = cu[:, 0:1] * self._r0 + cu[:, 1:2] * self._r1 + cu[:, 2:3] * self._r2  # (5, 3)
        dv = cv[:, 0:1] * self._r0 + cv[:, 1:2] * self._r2
        pts = np.empty((5, 4, 3))
        pts[:, 0] = self._base
        pts[:, 1:] = (u[..., None] * du[:, None, :] + v[..., None] * dv[:, None, :]) + self._base[:, None, :]
        if self.geom.mirror:
            pts[..., 0] *= -1.0
        return pts
