"""Inverse kinematics of the visible long fingers (docs/method.md §4), vectorised over fingers.

Two steps, as the thesis describes them:

1. **The 3-D tip** (:func:`select_goal`). The tip lies on the camera ray through
   its marker's pixel and must be reachable by the finger. The reachable set is a
   volume (3 DoF: MP flexion, PIP, MP abduction, with DIP = k PIP), so the ray
   crosses it along a segment: the depth is ambiguous. We resolve it with the
   synergy: the tip is taken where the ray meets the *synergy surface* (MP =
   eq. 3.3 of PIP, DIP = eq. 2.2, any abduction), a surface of revolution about
   the finger base's z axis. It is found exactly in the meridian plane: for each
   point (u_k, v_k) of the synergy profile curve, the ray meets the plane
   z = v_k at one point whose distance from the axis must equal u_k; sign changes
   of that residual along the curve are the crossings. Several crossings: the one
   nearest the previous frame's tip, else the least flexed. No crossing (the tip is
   beyond the model's reach, e.g. a real finger a little longer than the profile's):
   the ray point nearest the surface.
2. **The joints** reaching that point: :func:`solve_analytic` (closed form for
   abduction and MP, a Newton solve of the 1-D distance equation for PIP) or
   :func:`solve_ccd` (CCD exactly as §4: per joint from the tip's parent to the
   root, damped, clamped to the ranges and eq. 2.1, undone when worse; DIP follows
   PIP by eq. 2.2 in every update). ``tools/bench_ik.py`` compares the two.

Frames: every point here is in a finger's *base frame* (kinematics.py: straight
finger along +y, flexion toward +z, positive abduction toward +x), mm; angles are
degrees at the boundary, radians inside.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.joints import DIP, MP_ABD, MP_FLEX, PIP
from glovedrv.kinematics import HandGeometry, finger_tip_base, plane_tip, segment_lengths
from glovedrv.limits import JointLimits
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.synergy import poly

Arr = npt.NDArray[np.float64]

PROFILE_STEP_DEG = 0.5  # PIP step of the tabulated synergy curve (the crossing is interpolated between samples)
JUMP_TOL_MM = 15.0  # a residual jump larger than this between curve samples is the axis wrap, not a crossing
ABD_TOL_MM = 2.0  # crossings this far (sideways) outside the abduction range still count (then clamped)


# ---------------------------------------------------------------- rays

def pixel_rays_cam(pixels: Arr, camera: CameraProfile) -> Arr:
    """Unit camera-frame directions (N, 3) of the rays through ``pixels`` (N, 2), undistorted."""
    px = np.asarray(pixels, dtype=float).reshape(-1, 2)
    k = camera.intrinsics
    d = np.ones((len(px), 3))
    if any(camera.distortion):
        kmat = np.array([[k.fx, 0, k.cx], [0, k.fy, k.cy], [0, 0, 1.0]])
        dist = np.asarray(camera.distortion, dtype=float)
        d[:, :2] = cv2.undistortPoints(px.reshape(-1, 1, 2), kmat, dist).reshape(-1, 2)
    else:
        d[:, :2] = (px - (k.cx, k.cy)) / (k.fx, k.fy)
    return d / np.sqrt((d * d).sum(axis=1, keepdims=True))


def rays_to_base(dirs_cam: Arr, rotation: Arr, position_mm: Arr, geom: HandGeometry,
                 rows: npt.NDArray[np.intp]) -> tuple[Arr, Arr]:
    """Camera rays (camera centre, ``dirs_cam`` (F, 3)) -> origins and directions (F, 3) in each
    finger's base frame (``rows``: FINGERS rows). ``rotation``/``position_mm``: hand -> camera."""
    r = np.asarray(rotation, dtype=float)
    o_h = -(r.T @ np.asarray(position_mm, dtype=float))  # camera centre in the hand frame
    d_h = dirs_cam @ r  # = (R^T d^T)^T
    if geom.mirror:  # canonical (right-hand) frame: mirror x
        o_h = o_h * np.array([-1.0, 1.0, 1.0])
        d_h = d_h * np.array([-1.0, 1.0, 1.0])
    rb = geom.base_rot[rows]  # (F, 3, 3): columns = base axes in the hand frame
    o_b = np.einsum("fi,fij->fj", o_h[None, :] - geom.base_pos[rows], rb)
    d_b = np.einsum("fi,fij->fj", d_h, rb)
    return o_b, d_b


class RayCaster:
    """:func:`pixel_rays_cam` + :func:`rays_to_base` in plain Python for the few fingers of one frame
    (the per-frame path; numpy's per-call overhead dominates on 1-4 rays). Tests check they agree."""

    def __init__(self, geom: HandGeometry) -> None:
        self.geom = geom
        self.mirror = bool(geom.mirror)
        self.bases = [(geom.base_rot[i].tolist(), geom.base_pos[i].tolist()) for i in range(len(geom.base_pos))]

    def rays(self, pixels: Arr, camera: CameraProfile, rotation: Arr, position_mm: Arr,
             rows: list[int]) -> tuple[Arr, Arr]:
        """Origins and unit directions (F, 3) in the base frames of fingers ``rows`` (FINGERS rows) for their
        tips' ``pixels`` (F, 2), hand pose ``rotation``/``position_mm`` (hand -> camera), as :func:`rays_to_base`."""
        if any(camera.distortion):
            return rays_to_base(pixel_rays_cam(pixels, camera), rotation, position_mm, self.geom,
                                np.asarray(rows, dtype=np.intp))
        k = camera.intrinsics
        fx, fy, cx, cy = k.fx, k.fy, k.cx, k.cy
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(rotation, dtype=float).tolist()
        p0, p1, p2 = np.asarray(position_mm, dtype=float).tolist()
        sgn = -1.0 if self.mirror else 1.0
        ohx = -(r00 * p0 + r10 * p1 + r20 * p2) * sgn  # camera centre in the hand frame (mirrored: canonical)
        ohy = -(r01 * p0 + r11 * p1 + r21 * p2)
        ohz = -(r02 * p0 + r12 * p1 + r22 * p2)
        px = np.asarray(pixels, dtype=float).tolist()
        o_out, d_out = [], []
        for n, row in enumerate(rows):
            u, v = px[n]
            a, b = (u - cx) / fx, (v - cy) / fy
            nn = math.sqrt(a * a + b * b + 1.0)
            a, b, c = a / nn, b / nn, 1.0 / nn
            dhx = (a * r00 + b * r10 + c * r20) * sgn
            dhy = a * r01 + b * r11 + c * r21
            dhz = a * r02 + b * r12 + c * r22
            (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = self.bases[row][0]
            qx, qy, qz = (ohx - self.bases[row][1][0], ohy - self.bases[row][1][1], ohz - self.bases[row][1][2])
            o_out.append((qx * b00 + qy * b10 + qz * b20, qx * b01 + qy * b11 + qz * b21,
                          qx * b02 + qy * b12 + qz * b22))
            d_out.append((dhx * b00 + dhy * b10 + dhz * b20, dhx * b01 + dhy * b11 + dhz * b21,
                          dhx * b02 + dhy * b12 + dhz * b22))
        return np.array(o_out), np.array(d_out)


def base_to_hand(points_b: Arr, geom: HandGeometry, rows: npt.NDArray[np.intp]) -> Arr:
    """Base-frame points (F, 3) of fingers ``rows`` -> hand frame (mirrored for a left hand)."""
    p = np.einsum("fij,fj->fi", geom.base_rot[rows], points_b) + geom.base_pos[rows]
    if geom.mirror:
        p = p * np.array([-1.0, 1.0, 1.0])
    return p


def hand_to_base(points_h: Arr, geom: HandGeometry, rows: npt.NDArray[np.intp]) -> Arr:
    p = np.asarray(points_h, dtype=float)
    if geom.mirror:
        p = p * np.array([-1.0, 1.0, 1.0])
    return np.einsum("fi,fij->fj", p - geom.base_pos[rows], geom.base_rot[rows])


# ---------------------------------------------------------------- the finger model

@dataclass(frozen=True)
class FingerModel:
    """Per long finger (rows 1..4 -> index 0..3 here) arrays for IK, derived once from a profile."""

    lengths: Arr  # (4, 3) [L3, L2, L1] mm
    k_dip: float  # eq. 2.2 DIP / PIP
    lo: Arr  # (4, 4) joint lower limits, deg, FINGER_JOINTS order
    hi: Arr  # (4, 4)
    narrow_start: float  # eq. 2.1
    narrow_slope: float
    pip_grid: Arr  # (K,) deg
    mp_grid: Arr  # (4, K) deg, MP on the synergy
    u_grid: Arr  # (4, K) mm, synergy curve in the finger plane (along the straight finger)
    v_grid: Arr  # (4, K) mm, toward the palm
    abd_lim_grid: Arr  # (4, K, 2) deg, eq. 2.1 abduction bounds at the synergy MP
    d2_grid: Arr  # (4, J) squared MP-to-tip distance at PIP = 0, 1, .., (decreasing)

    def __post_init__(self) -> None:  # plain-Python copies for the scalar per-frame solver
        lim = np.radians(self.abd_lim_grid)
        object.__setattr__(self, "abd_trig", np.stack([np.cos(lim[..., 0]), np.sin(lim[..., 0]),
                                                       np.cos(lim[..., 1]), np.sin(lim[..., 1])]))  # (4, F, K)
        c_lo, s_lo, c_hi, s_hi = self.abd_trig
        object.__setattr__(self, "wedge_trig", (np.stack([c_hi, -c_lo]), np.stack([-s_hi, s_lo])))  # 2 x (2, F, K)
        for name, val in (("lengths_l", self.lengths.tolist()), ("lo_l", self.lo.tolist()),
                          ("hi_l", self.hi.tolist()), ("d2_l", self.d2_grid.tolist()),
                          ("neg_d2_l", (-self.d2_grid).tolist())):
            object.__setattr__(self, name, val)
        lo5, hi5 = np.zeros((5, 4)), np.zeros((5, 4))  # the thumb's row is not used here
        lo5[1:], hi5[1:] = self.lo, self.hi
        object.__setattr__(self, "_limits", JointLimits(lo5, hi5, self.narrow_start, self.narrow_slope))

    @classmethod
    def from_profile(cls, prof: HandProfile, geom: HandGeometry) -> FingerModel:
        limits = JointLimits.from_profile(prof)
        lo, hi = limits.lo, limits.hi
        k = float(prof.synergies.dip_per_pip)
        pip_hi = float(hi[1:, PIP].max())
        pip = np.arange(0.0, pip_hi + 1e-9, PROFILE_STEP_DEG)
        mp = np.clip(poly(prof.synergies.mp_from_pip, pip)[None, :], lo[1:, MP_FLEX, None], hi[1:, MP_FLEX, None])
        pipf = np.clip(pip[None, :], lo[1:, PIP, None], hi[1:, PIP, None])
        dip = np.clip(k * pipf, lo[1:, DIP, None], hi[1:, DIP, None])
        u, v = plane_tip(np.radians(mp), np.radians(pipf), np.radians(dip), geom.lengths[1:, :, None])
        n = prof.abduction_narrowing
        alo, ahi = limits.abduction_bounds(np.arange(1, 5)[:, None], mp)
        pj = np.radians(np.arange(0.0, pip_hi + 1e-9, 1.0))
        d2 = _dist2(pj[None, :], geom.lengths[1:, :, None], k)
        return cls(geom.lengths[1:].copy(), k, lo[1:].copy(), hi[1:].copy(), n.start_deg, n.slope,
                   pip, mp, u, v, np.stack([alo, ahi], axis=-1), d2)

    def rows_for(self, idx: npt.NDArray[np.intp]) -> tuple[Arr, Arr, Arr, Arr]:
        """(u_grid, v_grid, wedge cos, wedge sin) rows of fingers ``idx``, gathered once per finger subset."""
        key = tuple(idx.tolist())
        cache = self.__dict__.setdefault("_rows_cache", {})
        got = cache.get(key)
        if got is None:
            cw, sw = self.wedge_trig
            got = cache[key] = (self.u_grid[idx], self.v_grid[idx], cw[:, idx], sw[:, idx])
        return got

    @property
    def limits(self) -> JointLimits:
        """The profile's :class:`~glovedrv.limits.JointLimits` (long fingers: rows 1..4 = ``idx + 1``)."""
        return self._limits  # type: ignore[attr-defined,no-any-return]

    def abd_bounds(self, mp_deg: Arr, idx: npt.NDArray[np.intp]) -> tuple[Arr, Arr]:
        """eq. 2.1 bounds (deg) for fingers ``idx`` (0..3) at MP flexion ``mp_deg``."""
        return self.limits.abduction_bounds(idx + 1, mp_deg)


def _dist2(p: Arr, lengths: Arr, k: float) -> Arr:
    """Squared MP-to-tip distance with DIP = k PIP (independent of MP), p radians."""
    l3, l2, l1 = segment_lengths(lengths)
    return (l3 * l3 + l2 * l2 + l1 * l1 + 2 * l3 * l2 * np.cos(p) + 2 * l3 * l1 * np.cos((1 + k) * p)
            + 2 * l2 * l1 * np.cos(k * p))


def bend_for_reach(p: Arr, dist2_mm2: Arr, lengths: Arr, k: float, steps: int) -> Arr:
    """Newton's method on D^2(p) = ``dist2_mm2`` from the start ``p`` (F,) radians: the bend p of the middle
    joint (the distal one turning k p) that puts the tip at that squared distance from the chain's root;
    lengths (F, 3), or one chain's (3,), [L3, L2, L1]. The long fingers' PIP (DIP = k PIP) and the thumb's
    MP (IP = k MP)."""
    l3, l2, l1 = segment_lengths(lengths)
    for _ in range(steps):
        f = _dist2(p, lengths, k) - dist2_mm2
        df = -2 * (l3 * l2 * np.sin(p) + l3 * l1 * (1 + k) * np.sin((1 + k) * p) + l2 * l1 * k * np.sin(k * p))
        p = p - f / np.where(np.abs(df) > 1e-9, df, -1e-9)
    return p


# ---------------------------------------------------------------- step 1: the 3-D tip

@dataclass(frozen=True)
class Goal:
    """Where IK aims, per finger (F,): base-frame point, whether the ray met the synergy surface."""

    point: Arr  # (F, 3) base frame, mm
    hit: npt.NDArray[np.bool_]  # (F,) the ray crosses the synergy surface
    miss_mm: Arr  # (F,) ray-to-surface distance when it does not (0 when hit)
    pip_deg: Arr  # (F,) PIP of the synergy point (a good IK start)
    abd_deg: Arr  # (F,)


def select_goal(model: FingerModel, idx: npt.NDArray[np.intp], o: Arr, d: Arr,
                prev_angles: Arr | None = None) -> Goal:
    """The tip point on each ray (``o``, ``d``: (F, 3) base frame; ``idx``: fingers 0..3).

    ``prev_angles`` (F, 4) deg, the previous frame's joints of these fingers (NaN rows where
    unknown): among several crossings, the one nearest the previous tip wins; without it,
    the least flexed. A ray that crosses nowhere takes the curve sample nearest to it
    (in-plane radial residual and sideways excess over the abduction range, combined) and
    reports that distance as ``miss_mm``.
    """
    u_g, v_g, cw, sw = model.rows_for(idx)  # (F, K) curve, (2, F, K) wedge trig of these fingers
    dz = d[:, 2:3]
    if min(abs(v) for v in dz.ravel().tolist()) < 1e-9:
        dz = np.where(np.abs(dz) < 1e-9, 1e-9, dz)
    t = (v_g - o[:, 2:3]) / dz
    x = o[:, 0:1] + t * d[:, 0:1]
    y = o[:, 1:2] + t * d[:, 1:2]
    s = np.where(y >= 0.0, 1.0, -1.0)
    sx, sy = s * x, s * y
    e = s * np.sqrt(x * x + y * y) - u_g
    # sideways distance outside the abduction wedge [lo, hi] (eq. 2.1 at the synergy MP), by cross products:
    # both cross products at once, (2, F, K) = sx * [c_hi, -c_lo] + sy * [-s_hi, s_lo]
    ab = sx * cw + sy * sw
    side = np.maximum(ab[0], ab[1])
    ok = (side <= ABD_TOL_MM) & (t > 0)  # near the axis the abduction is ill-defined: judge in mm (side <= 0: inside)
    e0, e1 = e[:, :-1], e[:, 1:]
    cross = (e0 * e1 <= 0.0) & (np.abs(e0 - e1) < JUMP_TOL_MM) & (ok[:, :-1] & ok[:, 1:])
    f_n = len(idx)
    point = np.empty((f_n, 3))
    hit = np.zeros(f_n, dtype=bool)
    miss = np.zeros(f_n)
    pip = np.empty(f_n)
    abd_out = np.empty(f_n)
    fi, ki = np.nonzero(cross)
    cand: dict[int, list[int]] = {}
    for f, k in zip(fi.tolist(), ki.tolist(), strict=True):
        cand.setdefault(f, []).append(k)
    far = None
    for f in range(f_n):
        ks = cand.get(f)
        ox, oy, oz = o[f].tolist()
        dx, dy, dzf = d[f].tolist()
        if ks:
            hit[f] = True
            prev = None
            if len(ks) > 1 and prev_angles is not None and np.all(np.isfinite(prev_angles[f])):
                prev = finger_tip_base(prev_angles[f], model.lengths[idx[f]]).tolist()
            best = None
            for k in ks:
                ek, ek1 = float(e[f, k]), float(e[f, k + 1])
                fr = min(max(ek / (ek - ek1), 0.0), 1.0) if ek != ek1 else 0.0
                tk = float(t[f, k])
                tc = tk + fr * (float(t[f, k + 1]) - tk)
                score = float(k) if prev is None else math.dist((ox + tc * dx, oy + tc * dy, oz + tc * dzf), prev)
                if best is None or score < best[0]:
                    best = (score, k, fr, tc)
            assert best is not None
            _, k, fr, tc = best
            point[f] = (ox + tc * dx, oy + tc * dy, oz + tc * dzf)
            pip[f] = model.pip_grid[k] + fr * PROFILE_STEP_DEG
        else:  # no crossing: the nearest curve sample in front of the camera
            if far is None:
                side = np.maximum(side, 0.0)
                far = np.where(t > 0, np.sqrt(e * e + side * side), np.inf)
            k = int(np.argmin(far[f]))
            tk = float(t[f, k])
            point[f] = (ox + tk * dx, oy + tk * dy, oz + tk * dzf)
            miss[f] = far[f, k]
            pip[f] = model.pip_grid[k]
        sxf, syf = float(sx[f, k]), float(sy[f, k])
        abd_out[f] = math.degrees(math.atan2(sxf, syf))
    return Goal(point, hit, miss, pip, abd_out)


# ---------------------------------------------------------------- step 2a: closed form + Newton

def solve_analytic(model: FingerModel, idx: npt.NDArray[np.intp], goal: Arr, newton_steps: int = 3,
                   ) -> tuple[Arr, Arr]:
    """Joints reaching base-frame points ``goal`` (F, 3) under DIP = k PIP.

    Abduction and the finger plane come in closed form from the goal's direction;
    PIP from the MP-to-tip distance (independent of MP) by Newton's method on
    D^2(PIP) = |goal|^2 started from a tabulated inverse; then MP from the angle
    of the goal in the plane. Out-of-range results are clamped (MP first, then PIP
    re-fitted for the clamped MP on a 1-degree grid). Returns angles (F, 4) deg
    [mp_flex, mp_abd, pip, dip] and the residual tip error (F,) mm.
    """
    g = np.asarray(goal, dtype=float)
    lengths = model.lengths[idx]
    k = model.k_dip
    s = np.where(g[:, 1] >= 0.0, 1.0, -1.0)
    abd = np.arctan2(s * g[:, 0], s * g[:, 1])
    u = s * np.hypot(g[:, 0], g[:, 1])
    v = g[:, 2]
    dd2 = u * u + v * v
    d2g = model.d2_grid[idx]  # (F, J), decreasing with PIP
    j = np.clip((d2g > dd2[:, None]).sum(axis=1), 1, d2g.shape[1] - 1)
    rows = np.arange(len(idx))
    lo_d, hi_d = d2g[rows, j], d2g[rows, j - 1]
    p = np.radians((j - 1) + np.clip((hi_d - dd2) / np.where(hi_d > lo_d, hi_d - lo_d, 1.0), 0.0, 1.0))
    p = bend_for_reach(p, dd2, lengths, k, newton_steps)
    p_lo, p_hi = np.radians(model.lo[idx, PIP]), np.radians(model.hi[idx, PIP])
    p = np.clip(p, p_lo, p_hi)
    u0, v0 = plane_tip(np.zeros_like(p), p, k * p, lengths)
    m = np.arctan2(v, u) - np.arctan2(v0, u0)
    m = (m + np.pi) % (2 * np.pi) - np.pi
    m_lo, m_hi = np.radians(model.lo[idx, MP_FLEX]), np.radians(model.hi[idx, MP_FLEX])
    mc = np.clip(m, m_lo, m_hi)
    clamped = mc != m
    if clamped.any():  # MP at a limit: the PIP that brings the tip nearest the goal
        c = np.flatnonzero(clamped)
        pg = np.radians(np.arange(0.0, 101.0))[None, :]
        pg = np.clip(pg, p_lo[c, None], p_hi[c, None])
        uu, vv = plane_tip(mc[c, None], pg, k * pg, lengths[c][:, :, None])
        best = np.argmin((uu - u[c, None]) ** 2 + (vv - v[c, None]) ** 2, axis=1)
        p[c] = pg[np.arange(len(c)), best]
    mp_deg = np.degrees(mc)
    alo, ahi = model.abd_bounds(mp_deg, idx)
    abd_deg = np.clip(np.degrees(abd), alo, ahi)
    pip_deg = np.degrees(p)
    dip_deg = np.clip(k * pip_deg, model.lo[idx, DIP], model.hi[idx, DIP])
    ang = np.column_stack([mp_deg, abd_deg, pip_deg, dip_deg])
    err = np.linalg.norm(finger_tip_base(ang, lengths) - g, axis=1)
    return ang, err


def solve_analytic1(model: FingerModel, f: int, gx: float, gy: float, gz: float,
                    newton_steps: int = 3) -> tuple[list[float], float]:
    """:func:`solve_analytic` for one finger (index ``f`` 0..3) in plain Python (the per-frame path).

    Returns [mp_flex, mp_abd, pip, dip] degrees and the residual tip error, mm. Tests check
    that it agrees with the vectorised solver.
    """
    l3, l2, l1 = model.lengths_l[f]
    k = model.k_dip
    lo, hi = model.lo_l[f], model.hi_l[f]
    s = 1.0 if gy >= 0.0 else -1.0
    abd = math.atan2(s * gx, s * gy)
    u = s * math.hypot(gx, gy)
    v = gz
    dd2 = u * u + v * v
    d2g = model.d2_l[f]
    j = bisect.bisect_left(model.neg_d2_l[f], -dd2)  # first grid PIP whose distance^2 is below the goal's
    j = min(max(j, 1), len(d2g) - 1)
    hi_d, lo_d = d2g[j - 1], d2g[j]
    p = math.radians((j - 1) + min(max((hi_d - dd2) / (hi_d - lo_d) if hi_d > lo_d else 0.0, 0.0), 1.0))
    k1 = 1.0 + k
    for _ in range(newton_steps):
        fval = (l3 * l3 + l2 * l2 + l1 * l1 + 2 * l3 * l2 * math.cos(p) + 2 * l3 * l1 * math.cos(k1 * p)
                + 2 * l2 * l1 * math.cos(k * p) - dd2)
        df = -2 * (l3 * l2 * math.sin(p) + l3 * l1 * k1 * math.sin(k1 * p) + l2 * l1 * k * math.sin(k * p))
        if abs(df) < 1e-9:
            break
        p -= fval / df
    p = min(max(p, math.radians(lo[PIP])), math.radians(hi[PIP]))
    u0 = l3 + l2 * math.cos(p) + l1 * math.cos(k1 * p)
    v0 = l2 * math.sin(p) + l1 * math.sin(k1 * p)
    m = math.atan2(v, u) - math.atan2(v0, u0)
    m = (m + math.pi) % (2 * math.pi) - math.pi
    m_lo, m_hi = math.radians(lo[MP_FLEX]), math.radians(hi[MP_FLEX])
    if not m_lo <= m <= m_hi:  # MP at a limit: fall back to the vectorised solver's refit
        ang, err = solve_analytic(model, np.array([f]), np.array([[gx, gy, gz]]), newton_steps)
        return ang[0].tolist(), float(err[0])
    mp_deg = math.degrees(m)
    alo, ahi = model.limits.abduction_bounds1(f + 1, mp_deg)
    abd_deg = min(max(math.degrees(abd), alo), ahi)
    pip_deg = math.degrees(p)
    dip_deg = min(max(k * pip_deg, lo[DIP]), hi[DIP])
    # residual with the (possibly clamped) angles
    mr, ar, pr, dr = m, math.radians(abd_deg), p, math.radians(dip_deg)
    uu = l3 * math.cos(mr) + l2 * math.cos(mr + pr) + l1 * math.cos(mr + pr + dr)
    vv = l3 * math.sin(mr) + l2 * math.sin(mr + pr) + l1 * math.sin(mr + pr + dr)
    err = math.sqrt((math.sin(ar) * uu - gx) ** 2 + (math.cos(ar) * uu - gy) ** 2 + (vv - gz) ** 2)
    return [mp_deg, abd_deg, pip_deg, dip_deg], err


# ---------------------------------------------------------------- step 2b: CCD (§4)

def solve_ccd(model: FingerModel, idx: npt.NDArray[np.intp], goal: Arr, init_deg: Arr | None = None,
              max_iter: int = 30, tol_mm: float = 0.1, max_step_deg: float = 30.0) -> tuple[Arr, Arr, Arr]:
    """CCD IK exactly as docs/method.md §4, vectorised over fingers.

    Per iteration, for each joint from the tip's parent to the root -- PIP (DIP
    follows by eq. 2.2), MP flexion, MP abduction -- the joint turns by the angle
    from E = e - c to G = g - c about its axis, damped (at most ``max_step_deg``;
    PIP's step is divided by the tip's angular rate about PIP with the coupled DIP,
    1 + k (E.w)/|E|^2, w the distal link, so the tip does not overshoot G), clamped
    to the ranges and eq. 2.1, and undone where the tip ends farther from g.
    Returns angles (F, 4) deg, residual (F,) mm, iterations used (F,).
    """
    g = np.asarray(goal, dtype=float)
    f_n = len(idx)
    lengths = model.lengths[idx]
    l3, l1 = lengths[:, 0], lengths[:, 2]
    k = model.k_dip
    if init_deg is None:
        ang = np.zeros((f_n, 4))
    else:
        ang = np.array(init_deg, dtype=float, copy=True)
    ang = model.limits.clamp_fingers(idx + 1, ang)
    step = np.radians(max_step_deg)
    err = np.linalg.norm(finger_tip_base(ang, lengths) - g, axis=1)
    iters = np.zeros(f_n, dtype=int)
    for _ in range(max_iter):
        active = err >= tol_mm
        if not active.any():
            break
        iters += active
        for joint in (PIP, MP_FLEX, MP_ABD):
            t = np.radians(ang)
            ab, m, p = t[:, MP_ABD], t[:, MP_FLEX], t[:, PIP]
            du = np.stack([np.sin(ab), np.cos(ab), np.zeros(f_n)], axis=1)
            dv = np.array([0.0, 0.0, 1.0])
            e = finger_tip_base(ang, lengths)
            if joint == MP_ABD:
                axis = np.broadcast_to(np.array([0.0, 0.0, -1.0]), (f_n, 3))
                c = np.zeros((f_n, 3))
            else:
                axis = np.stack([np.cos(ab), -np.sin(ab), np.zeros(f_n)], axis=1)  # du x dv
                c = np.zeros((f_n, 3)) if joint == MP_FLEX else l3[:, None] * (np.cos(m)[:, None] * du
                                                                                 + np.sin(m)[:, None] * dv)
            ev, gv = e - c, g - c
            ev = ev - np.sum(ev * axis, axis=1, keepdims=True) * axis
            gv = gv - np.sum(gv * axis, axis=1, keepdims=True) * axis
            phi = np.arctan2(np.sum(np.cross(ev, gv) * axis, axis=1), np.sum(ev * gv, axis=1))
            if joint == PIP:
                a3 = m + p + np.radians(ang[:, DIP])
                w = l1[:, None] * (np.cos(a3)[:, None] * du + np.sin(a3)[:, None] * dv)
                rate = 1.0 + k * np.sum(ev * w, axis=1) / np.maximum(np.sum(ev * ev, axis=1), 1e-9)
                phi = phi / np.where(rate > 0.2, rate, 0.2)
            delta = np.degrees(np.clip(phi, -step, step))
            trial = ang.copy()
            trial[:, joint] += np.where(active, delta, 0.0)
            if joint == PIP:
                trial[:, DIP] = k * trial[:, PIP]
            trial = model.limits.clamp_fingers(idx + 1, trial)
            new_err = np.linalg.norm(finger_tip_base(trial, lengths) - g, axis=1)
            better = new_err < err
            ang = np.where(better[:, None], trial, ang)
            err = np.where(better, new_err, err)
    return ang, err, iters


