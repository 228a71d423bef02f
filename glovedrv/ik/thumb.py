"""The thumb's IK for a visible thumb tip (§4).

Thumb joint columns: cm_palmar, cm_radial, mp, ip. IP follows MP
by eq. 2.3 (IP = k MP, profile ``ip_per_mp``) everywhere here. The thumb's
synergy (MP from CM palmar, eq. 4.6; joints from the total angle, eq. 4.7) is
:class:`glovedrv.synergy.ThumbSynergy`.

- :class:`ThumbModel`: IK. The tip's depth on the camera ray is resolved as for the
  long fingers, by the synergy: the tip is taken on the surface swept by (CM
  palmar, CM radial) with MP = eq. 4.6(CM) (``radial="solved"``, default: the
  visible tip shows the radial angle), or by (CM palmar, MP) with CM radial =
  eq. 4.8(T) (``radial="synergy"``). A coarse grid of that surface is projected
  into the image and refined by Gauss-Newton on the reprojection error; the
  surface point is the 3-D goal, which :func:`ThumbModel.solve_newton` (3 DoF,
  damped least squares) or :func:`ThumbModel.solve_ccd` (§4 CCD) then reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from glovedrv.joints import CM_PALMAR, CM_RADIAL, T_IP, T_MP
from glovedrv.kinematics import HandGeometry, plane_tip, thumb_frames, thumb_tip_base
from glovedrv.limits import JointLimits
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.synergy import ThumbSynergy

Arr = npt.NDArray[np.float64]

GRID_STEP_DEG = 3.0  # coarse surface grid for the visible-thumb search
GN_STEPS = 5  # Gauss-Newton refinements of the grid's best point
FD_DEG = 0.05  # finite-difference step of the Jacobians
_RAD = math.pi / 180.0  # math.radians(x) == x * _RAD exactly
DEFAULT_INIT_DEG = (30.0, 20.0, 20.0, 0.0)  # the iterative solvers' start without a better guess (then clamped)


def _solve_small(h: list[list[float]], b: list[float]) -> list[float]:
    """Solve the 2x2 or 3x3 system h x = b (Cramer's rule; h symmetric positive definite here)."""
    if len(b) == 2:
        (a, c), (_, d) = h
        det = a * d - c * h[1][0]
        return [(b[0] * d - c * b[1]) / det, (a * b[1] - h[1][0] * b[0]) / det]
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = h
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    b0, b1, b2 = b
    x0 = (b0 * c00 + a01 * (a12 * b2 - b1 * a22) + a02 * (b1 * a21 - a11 * b2)) / det
    x1 = (a00 * (b1 * a22 - a12 * b2) + b0 * c01 + a02 * (a10 * b2 - b1 * a20)) / det
    x2 = (a00 * (a11 * b2 - b1 * a21) + a01 * (b1 * a20 - a10 * b2) + b0 * c02) / det
    return [x0, x1, x2]


# ---------------------------------------------------------------- closed form to a point

THUMB_REACH_SAMPLES = 301  # MP samples of the reach curve that start the Newton solve
THUMB_NEWTON_STEPS = 3


def thumb_reach_curve(limits: JointLimits, lengths: Arr) -> tuple[Arr, Arr]:
    """(MP samples (S,) radians over the MP range, |tip - CM|^2 (S,) mm^2 at each, IP = k MP): the start of
    :func:`solve_thumb_analytic`'s distance equation (build once per profile)."""
    k_ip = limits.ip_per_mp
    grid = np.radians(np.linspace(float(limits.lo[0, T_MP]), float(limits.hi[0, T_MP]), THUMB_REACH_SAMPLES))
    u, v = plane_tip(np.zeros_like(grid), grid, k_ip * grid, np.asarray(lengths, dtype=float))
    return grid, u * u + v * v


def solve_thumb_analytic(limits: JointLimits, lengths: Arr, goal_base: Arr,
                         reach: tuple[Arr, Arr] | None = None) -> tuple[Arr, Arr]:
    """Thumb joints (k, 4) deg reaching base-frame points ``goal_base`` (k, 3) mm, IP = k MP, in closed form.

    |tip - CM| depends on MP alone: MP solves that distance equation (the nearest sample of the reach
    curve, :func:`thumb_reach_curve` -- pass ``reach`` to reuse one -- then Newton,
    :func:`glovedrv.ik.fingers.bend_for_reach`, kept in the MP range). With u, v the tip's coordinates
    along the metacarpal and toward its flexion side, y = u cos(palmar) gives CM palmar and
    (x, z) = (u sin(palmar), v) turned by the radial angle gives CM radial (:func:`thumb_tip_base`).
    Results are clamped (:meth:`JointLimits.clamp_thumb`); returns the angles and the tip's distance to
    each goal, mm.
    """
    from glovedrv.ik.fingers import bend_for_reach

    q = np.asarray(goal_base, dtype=float)
    lengths = np.asarray(lengths, dtype=float)  # (3,) [L03, L02, L01]
    k_ip = limits.ip_per_mp
    grid, reach2 = reach if reach is not None else thumb_reach_curve(limits, lengths)
    d2 = np.einsum("ij,ij->i", q, q)
    i = np.argmin(np.abs(reach2 - d2[:, None]), axis=1)
    m = bend_for_reach(grid[i], d2, lengths, k_ip, THUMB_NEWTON_STEPS)
    m = np.clip(m, grid[0], grid[-1])
    u, v = plane_tip(np.zeros_like(m), m, k_ip * m, lengths)
    p = np.arccos(np.clip(q[:, 1] / np.maximum(u, 1e-9), -1.0, 1.0))
    r = np.arctan2(q[:, 2], q[:, 0]) - np.arctan2(v, u * np.sin(p))
    r = (r + np.pi) % (2 * np.pi) - np.pi
    out = np.empty((len(q), 4))
    out[:, CM_PALMAR], out[:, CM_RADIAL], out[:, T_MP] = np.degrees(p), np.degrees(r), np.degrees(m)
    out[:, T_IP] = 0.0
    ang = limits.clamp_thumb(out)
    return ang, np.linalg.norm(thumb_tip_base(ang, lengths) - q, axis=1)


# ---------------------------------------------------------------- IK

@dataclass(frozen=True)
class ThumbIKResult:
    angles_deg: Arr  # (4,)
    goal_base: Arr  # (3,) base frame, mm
    residual_px: float  # reprojection error of the synergy-surface point
    tip_error_mm: float  # |IK tip - goal|


class ThumbModel:
    """Visible-thumb IK for one profile (see the module docstring)."""

    def __init__(self, prof: HandProfile, geom: HandGeometry, radial: str = "solved") -> None:
        if radial not in ("solved", "synergy"):
            raise ValueError(f"radial must be 'solved' or 'synergy', got {radial!r}")
        self.syn = ThumbSynergy.from_profile(prof)
        self.limits = JointLimits.from_profile(prof)
        self.radial_mode = radial
        self._radial_coupled = radial == "synergy"  # CM radial follows eq. 4.8 instead of being solved
        self.lengths = geom.lengths[0].copy()
        self.rot = geom.base_rot[0].copy()
        self.pos = geom.base_pos[0].copy()
        self.mirror = geom.mirror
        lo, hi = self.syn.lo, self.syn.hi
        second = (CM_RADIAL if radial == "solved" else T_MP)
        self.p_lo = np.array([lo[CM_PALMAR], lo[second]])
        self.p_hi = np.array([hi[CM_PALMAR], hi[second]])
        g0 = np.arange(self.p_lo[0], self.p_hi[0] + 1e-9, GRID_STEP_DEG)
        g1 = np.arange(self.p_lo[1], self.p_hi[1] + 1e-9, GRID_STEP_DEG)
        mesh = np.stack(np.meshgrid(g0, g1, indexing="ij"), axis=-1).reshape(-1, 2)
        self.grid_params = mesh
        self.grid_params_l = mesh.tolist()
        self.grid_base = thumb_tip_base(self.angles(mesh), self.lengths)
        self._grid_h = np.vstack([self.grid_base.T, np.ones(len(mesh))])  # (4, N) homogeneous, rows contiguous
        self._len = tuple(self.lengths.tolist())

    def _clamp(self, ang: Arr) -> Arr:
        """The profile's thumb limits with the couplings of this solver's mode."""
        return self.limits.clamp_thumb(ang, self._radial_coupled)

    def angles(self, params: Arr) -> Arr:
        """Surface parameters (..., 2) -> thumb angles (..., 4) deg."""
        params = np.asarray(params, dtype=float)
        cm = params[..., 0]
        if self.radial_mode == "solved":
            mp = self.syn.mp(cm)
            rad = params[..., 1]
        else:
            mp = params[..., 1]
            rad = self.limits.thumb_radial(cm + mp + self.limits.thumb_ip(mp))
        return np.stack([cm, rad, mp, self.limits.thumb_ip(mp)], axis=-1)

    def _angles1(self, q0: float, q1: float) -> tuple[float, float, float, float]:
        """Scalar :meth:`angles` (the per-frame path)."""
        lim = self.limits
        if self.radial_mode == "solved":
            mp = self.syn.mp1(q0)
            return q0, q1, mp, lim.thumb_ip1(mp)
        ip = lim.thumb_ip1(q1)
        return q0, lim.thumb_radial1(q0 + q1 + ip), q1, ip

    def _tip1(self, ang: tuple[float, float, float, float]) -> tuple[float, float, float]:
        """Scalar :func:`thumb_tip_base`."""
        cm, r, mp, ip = ang
        cm, r, mp, ip = cm * _RAD, r * _RAD, mp * _RAD, ip * _RAD  # = math.radians, without the calls
        l3, l2, l1 = self._len
        cos, sin = math.cos, math.sin
        u = l3 + l2 * cos(mp) + l1 * cos(mp + ip)
        v = l2 * sin(mp) + l1 * sin(mp + ip)
        cr, sr, sp = cos(r), sin(r), sin(cm)
        return u * cr * sp - v * sr, u * cos(cm), u * sr * sp + v * cr

    def solve_pixel(self, pixel: Arr, rotation: Arr, position_mm: Arr, camera: CameraProfile,
                    solver: str = "newton") -> ThumbIKResult:
        """IK for the thumb tip seen at ``pixel`` (u, v), given the hand pose (hand -> camera)."""
        r = np.asarray(rotation, dtype=float)
        t = np.asarray(position_mm, dtype=float)
        ki = camera.intrinsics
        fx, fy, cx, cy = ki.fx, ki.fy, ki.cx, ki.cy
        if any(camera.distortion):
            from glovedrv.ik.fingers import pixel_rays_cam

            d = pixel_rays_cam(np.asarray(pixel, float)[None], camera)[0]
            px, py = fx * d[0] / d[2] + cx, fy * d[1] / d[2] + cy
        else:
            px, py = float(pixel[0]), float(pixel[1])
        # base frame -> camera: p_c = M p_b + c
        rot_h = self.rot * np.array([[-1.0], [1.0], [1.0]]) if self.mirror else self.rot
        pos_h = self.pos * np.array([-1.0, 1.0, 1.0]) if self.mirror else self.pos
        mm = r @ rot_h
        cc = r @ pos_h + t
        # project the grid: with K' = [[fx, 0, cx - px], [0, fy, cy - py], [0, 0, 1]], q = K' (M p + c) holds the
        # pixel offsets times depth, (du, dv) = q[:2] / q[2]; one matmul instead of per-column arithmetic
        # (rows of a 3 x N product are contiguous: far cheaper than column views of an N x 3 one)
        kp = np.array([[fx, 0.0, cx - px], [0.0, fy, cy - py], [0.0, 0.0, 1.0]])
        x, y, z = (kp @ np.column_stack([mm, cc])) @ self._grid_h
        du, dv = x / z, y / z
        best = int(np.argmin(du * du + dv * dv))
        q0, q1 = self.grid_params_l[best]
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = mm.tolist()
        c0, c1, c2 = cc.tolist()

        def residual(a0: float, a1: float) -> tuple[float, float]:
            x, y, z = self._tip1(self._angles1(a0, a1))
            zc = m20 * x + m21 * y + m22 * z + c2
            return (fx * (m00 * x + m01 * y + m02 * z + c0) / zc + cx - px,
                    fy * (m10 * x + m11 * y + m12 * z + c1) / zc + cy - py)

        lo0, lo1 = self.p_lo.tolist()
        hi0, hi1 = self.p_hi.tolist()
        e0, e1 = residual(q0, q1)
        for _ in range(GN_STEPS):  # Gauss-Newton on the 2 surface parameters, forward differences
            if e0 * e0 + e1 * e1 < 0.0025:
                break
            a0, a1 = residual(q0 + FD_DEG, q1)
            b0, b1 = residual(q0, q1 + FD_DEG)
            j00, j10 = (a0 - e0) / FD_DEG, (a1 - e1) / FD_DEG
            j01, j11 = (b0 - e0) / FD_DEG, (b1 - e1) / FD_DEG
            h00 = j00 * j00 + j10 * j10 + 1e-3
            h01 = j00 * j01 + j10 * j11
            h11 = j01 * j01 + j11 * j11 + 1e-3
            g0 = j00 * e0 + j10 * e1
            g1 = j01 * e0 + j11 * e1
            det = h00 * h11 - h01 * h01
            n0 = min(max(q0 - (h11 * g0 - h01 * g1) / det, lo0), hi0)
            n1 = min(max(q1 - (h00 * g1 - h01 * g0) / det, lo1), hi1)
            f0, f1 = residual(n0, n1)
            if f0 * f0 + f1 * f1 >= e0 * e0 + e1 * e1:
                break
            q0, q1, e0, e1 = n0, n1, f0, f1
        ang_t = self._angles1(q0, q1)
        bx, by, bz = self._tip1(ang_t)
        res_px = math.hypot(e0, e1)
        # the 3-D goal: the ray point nearest the surface point (the surface point itself when it projects exactly);
        # in the base frame (mm is orthonormal): ray = (d_cam @ mm) / |.|, camera centre o = -(cc @ mm)
        dxc, dyc = (px - cx) / fx, (py - cy) / fy
        rx, ry, rz = dxc * m00 + dyc * m10 + m20, dxc * m01 + dyc * m11 + m21, dxc * m02 + dyc * m12 + m22
        nr = math.sqrt(rx * rx + ry * ry + rz * rz)
        rx, ry, rz = rx / nr, ry / nr, rz / nr
        ox, oy, oz = (-(c0 * m00 + c1 * m10 + c2 * m20), -(c0 * m01 + c1 * m11 + c2 * m21),
                      -(c0 * m02 + c1 * m12 + c2 * m22))
        tr = (bx - ox) * rx + (by - oy) * ry + (bz - oz) * rz
        gx, gy, gz = ox + tr * rx, oy + tr * ry, oz + tr * rz
        goal = np.array([gx, gy, gz])
        ang = np.array(ang_t)
        if res_px < 0.5:  # the surface point is on the ray: IK to it returns it unchanged
            return ThumbIKResult(ang, goal, res_px, math.sqrt((bx - gx) ** 2 + (by - gy) ** 2 + (bz - gz) ** 2))
        if solver == "ccd":
            ang2, err = self.solve_ccd(goal, init_deg=ang)
        else:
            ang2, err = self.solve_newton((gx, gy, gz), ang_t)
        return ThumbIKResult(ang2, goal, res_px, err)

    def solve_newton(self, goal_base: npt.ArrayLike, init_deg: npt.ArrayLike | None = None, max_iter: int = 20,
                     tol_mm: float = 0.05) -> tuple[Arr, float]:
        """Damped least squares (Levenberg-Marquardt) on (CM palmar, MP, CM radial) -- without CM radial when
        it follows the synergy -- with IP = k MP, to reach the base-frame point ``goal_base`` (3,) mm.

        Forward-difference Jacobian, steps of at most 20 degrees per joint, every candidate clamped with the
        thumb's couplings (:meth:`glovedrv.limits.JointLimits.clamp_thumb1`). Plain floats: with 2-3 unknowns
        numpy's per-call cost would dominate. Returns angles (4,) deg and the tip's distance to the goal, mm.
        """
        if isinstance(goal_base, tuple):  # the per-frame caller passes plain floats
            gx, gy, gz = goal_base
        else:
            gx, gy, gz = np.asarray(goal_base, dtype=float).reshape(3).tolist()
        free = (CM_PALMAR, T_MP, CM_RADIAL) if self.radial_mode == "solved" else (CM_PALMAR, T_MP)
        n = len(free)
        tip1, clamp1, coupled = self._tip1, self.limits.clamp_thumb1, self._radial_coupled
        if init_deg is None:
            init_deg = DEFAULT_INIT_DEG
        ang = clamp1(list(init_deg) if isinstance(init_deg, tuple) else np.asarray(init_deg, dtype=float).tolist(),
                     coupled)
        lam = 1e-2
        for _ in range(max_iter):
            x0, y0, z0 = tip1(ang)  # type: ignore[arg-type]
            f0, f1, f2 = x0 - gx, y0 - gy, z0 - gz
            err = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
            if err < tol_mm:
                break
            cols = []
            for j in free:
                tr = list(ang)
                tr[j] += FD_DEG
                x1, y1, z1 = tip1(clamp1(tr, coupled))  # type: ignore[arg-type]
                cols.append(((x1 - x0) / FD_DEG, (y1 - y0) / FD_DEG, (z1 - z0) / FD_DEG))
            # (J^T J + lam I) delta = -J^T f, solved by Cramer's rule (n = 2 or 3)
            h = [[cols[i][0] * cols[j][0] + cols[i][1] * cols[j][1] + cols[i][2] * cols[j][2]
                  + (lam if i == j else 0.0) for j in range(n)] for i in range(n)]
            b = [-(c[0] * f0 + c[1] * f1 + c[2] * f2) for c in cols]
            delta = _solve_small(h, b)
            cand = list(ang)
            for j, dj in zip(free, delta, strict=True):
                cand[j] += -20.0 if dj < -20.0 else (20.0 if dj > 20.0 else dj)
            clamp1(cand, coupled)
            x2, y2, z2 = tip1(cand)  # type: ignore[arg-type]
            e2 = math.sqrt((x2 - gx) ** 2 + (y2 - gy) ** 2 + (z2 - gz) ** 2)
            if e2 < err:
                ang, lam = cand, max(lam * 0.3, 1e-6)
            else:
                lam *= 10.0
                if lam > 1e6:
                    break
        x0, y0, z0 = tip1(ang)  # type: ignore[arg-type]
        return np.array(ang), math.sqrt((x0 - gx) ** 2 + (y0 - gy) ** 2 + (z0 - gz) ** 2)

    def solve_ccd(self, goal_base: Arr, init_deg: Arr | None = None, max_iter: int = 30,
                  tol_mm: float = 0.1, max_step_deg: float = 30.0) -> tuple[Arr, float]:
        """§4 CCD for the thumb: MP (IP follows, damped by the tip's rate), CM palmar, CM radial."""
        g = np.asarray(goal_base, dtype=float)
        ang = self._clamp(np.array(DEFAULT_INIT_DEG if init_deg is None else init_deg, dtype=float))
        err = float(np.linalg.norm(thumb_tip_base(ang, self.lengths) - g))
        order = [(T_MP, 2), (CM_PALMAR, 1)] + ([(CM_RADIAL, 0)] if self.radial_mode == "solved" else [])
        step = math.radians(max_step_deg)
        for _ in range(max_iter):
            if err < tol_mm:
                break
            for joint, frame in order:
                origins, axes = thumb_frames(ang, self.lengths)
                c, axis = origins[frame], axes[frame]
                e = origins[4]
                ev, gv = e - c, g - c
                ev = ev - (ev @ axis) * axis
                gv = gv - (gv @ axis) * axis
                phi = math.atan2(float(np.cross(ev, gv) @ axis), float(ev @ gv))
                if joint == T_MP:  # IP turns k times as much: divide by the tip's angular rate about MP
                    w = origins[4] - origins[3]
                    w = w - (w @ axis) * axis
                    rate = 1.0 + self.syn.k_ip * float(ev @ w) / max(float(ev @ ev), 1e-9)
                    phi /= max(rate, 0.2)
                trial = ang.copy()
                trial[joint] += math.degrees(max(-step, min(step, phi)))
                trial = self._clamp(trial)
                e2 = float(np.linalg.norm(thumb_tip_base(trial, self.lengths) - g))
                if e2 < err:
                    ang, err = trial, e2
        return ang, err
