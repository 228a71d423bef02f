"""Shadow space (docs/method.md §6): the regions other phalanges hide from the camera, and Table 2.5.

A phalanx ``kd`` (finger k, link d) is a capsule: the segment between its two joint points (from
:func:`glovedrv.kinematics.forward`, moved to the camera frame) with radius ``geom.radii[k, d]``
(+ ``margin_mm``). Its shadow region ``S_kd`` is every point X such that the segment from the camera
centre (the camera frame's origin) to X passes within the radius of the phalanx axis, at a point of
the segment before X (the phalanx is nearer than X). :func:`in_shadow` tests many points against many
capsules at once.

The thesis counts only the phalanges of *other* fingers. Two optional occluders go beyond it
(``ShadowSettings.own_finger``, ``.palm``): the finger's own proximal phalanx and the palm slab, which
are what hide fingertips curled behind the hand in the dorsal view.

:meth:`ShadowModel.step_many` applies Table 2.5 to continuation fits (§5) and returns the pose to use and
the pattern that chose it. Its per-frame path is fused: one forward-kinematics call for
the current and the previous view, one capsule + palm test for every tip of both views, one more for
every pattern 3 / 4 candidate of every finger. tests/test_temporal_shadow_fast.py checks it against a
straightforward per-view version (same answers).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from glovedrv.geometry import project
from glovedrv.kinematics import HandFk, HandGeometry, finger_points, forward
from glovedrv.limits import JointLimits
from glovedrv.profile.models import CameraProfile, HandProfile, ShadowSettings
from glovedrv.temporal.continuation import PAIR_X, PAIR_Y, SIDE, ContinuationFit

log = logging.getLogger(__name__)

Arr = npt.NDArray[np.float64]
# (row, target (3,) hand frame mm) -> (4,) degrees of that finger, or None
IkSolver = Callable[[int, Arr], "Arr | None"]


@dataclass(frozen=True)
class Capsules:
    """Occluding phalanges in the camera frame: ``a``, ``b`` (m, 3) mm axis ends, ``radius_mm`` (m,)."""

    a: Arr
    b: Arr
    radius_mm: Arr
    ids: tuple[tuple[int, int], ...]  # (finger row, link 0 proximal / 1 middle / 2 distal)

    @property
    def centres(self) -> Arr:
        return 0.5 * (self.a + self.b)


@dataclass(frozen=True)
class View:
    """One frame's geometry as the shadow test needs it."""

    pose_deg: Arr  # (5, 4) degrees: every finger's pose in that frame
    rotation: Arr  # (3, 3) hand -> camera
    position_mm: Arr  # (3,) hand origin in the camera frame
    _cache: dict[int, Arr] = field(default_factory=dict, compare=False, repr=False)

    def joints(self, geom: HandGeometry) -> Arr:
        """(5, 4, 3) camera-frame joint points of ``pose_deg`` (cached per geometry)."""
        got = self._cache.get(id(geom))
        if got is None:
            got = self._cache[id(geom)] = forward(self.pose_deg, geom) @ self.rotation.T + self.position_mm
        return got

    def finger(self, geom: HandGeometry, row: int, finger_poses: Arr) -> Arr:
        """(k, 4, 3) camera-frame joints of finger ``row`` at each of ``finger_poses`` (k, 4)."""
        return finger_points(geom, row, finger_poses) @ self.rotation.T + self.position_mm


@dataclass(frozen=True)
class ShadowResult:
    angles_deg: Arr  # (4,) the finger's pose to use (clamped)
    pattern: int  # 1..4 (Table 2.5)
    action: str  # estimate | keep | history | reverse | ray | left_image


def capsules(joints_cam: Arr, geom: HandGeometry, exclude_row: int, margin_mm: float = 0.0) -> Capsules:
    """Every phalanx of the fingers other than ``exclude_row``; ``joints_cam`` (5, 4, 3)."""
    rows = [r for r in range(5) if r != exclude_row]
    a = joints_cam[rows][:, :3].reshape(-1, 3)
    b = joints_cam[rows][:, 1:].reshape(-1, 3)
    rad = geom.radii[rows].reshape(-1) + margin_mm
    ids = tuple((r, d) for r in rows for d in range(3))
    return Capsules(a, b, rad, ids)


def segment_distances(p: Arr, a: Arr, b: Arr) -> tuple[Arr, Arr]:
    """Closest approach of camera segments ``0 -> p`` (k, 3) and phalanx axes ``a -> b`` (m, 3), or
    (k, m, 3) for a different set of axes per point.

    Returns ``(distance (k, m) mm, s (k, m))`` where ``s`` in [0, 1] is the closest point's parameter
    along ``0 -> p`` (Ericson, Real-Time Collision Detection, 5.1.9, vectorised).
    """
    if a.ndim == 2:
        a, b = a[None], b[None]
    d1 = p[:, None, :]  # (k, 1, 3), segment from the origin
    d2 = b - a  # (1 or k, m, 3)
    r = -a  # p1 - p2 with p1 = 0
    aa = np.sum(d1 * d1, axis=-1)  # (k, 1)
    e = np.sum(d2 * d2, axis=-1)  # (1, m)
    f = np.sum(d2 * r, axis=-1)  # (1, m)
    c = np.sum(d1 * r, axis=-1)  # (k, m)
    bb = np.sum(d1 * d2, axis=-1)  # (k, m)
    denom = aa * e - bb * bb
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > 1e-12, np.clip((bb * f - c * e) / denom, 0.0, 1.0), 0.0)
        t = (bb * s + f) / e
        s = np.where(t < 0, np.clip(-c / aa, 0.0, 1.0), np.where(t > 1, np.clip((bb - c) / aa, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    diff = s[..., None] * d1 - (a + t[..., None] * d2)
    return np.sqrt(np.einsum("kmi,kmi->km", diff, diff)), s


def in_shadow(points_cam: Arr, caps: Capsules) -> Arr:
    """(k,) bool: each camera-frame point lies in the shadow region of at least one capsule."""
    pts = np.atleast_2d(np.asarray(points_cam, dtype=float))
    if caps.a.shape[0] == 0:
        return np.zeros(pts.shape[0], dtype=bool)
    dist, s = segment_distances(pts, caps.a, caps.b)
    return np.any((dist < caps.radius_mm[None]) & (s < 1.0 - 1e-9), axis=1)


def _clip01(x: Arr) -> Arr:
    return np.minimum(np.maximum(x, 0.0), 1.0)  # np.clip(x, 0, 1) without its wrapper


def _segment_hits(p: Arr, a: Arr, b: Arr, radius: Arr) -> Arr:
    """(k,) bool: the camera segment ``0 -> p[i]`` passes within ``radius[i, j]`` of axis ``a[i, j] -> b[i, j]``
    before ``p[i]`` for some j. ``p`` (k, 3), ``a``, ``b`` (k, m, 3), ``radius`` (k, m); the arithmetic of
    :func:`segment_distances` with fewer numpy calls (the caller suppresses floating-point warnings)."""
    d2 = b - a
    aa = np.einsum("ki,ki->k", p, p)[:, None]
    e = np.einsum("kmi,kmi->km", d2, d2)
    f = -np.einsum("kmi,kmi->km", d2, a)
    c = -np.einsum("ki,kmi->km", p, a)
    bb = np.einsum("ki,kmi->km", p, d2)
    denom = aa * e - bb * bb
    s = np.where(denom > 1e-12, _clip01((bb * f - c * e) / denom), 0.0)
    t = (bb * s + f) / e
    s = np.where(t < 0, _clip01(-c / aa), np.where(t > 1, _clip01((bb - c) / aa), s))
    t = _clip01(t)
    diff = s[..., None] * p[:, None, :] - (a + t[..., None] * d2)
    dist = np.sqrt(np.einsum("kmi,kmi->km", diff, diff))
    return ((dist < radius) & (s < 1.0 - 1e-9)).any(axis=1)


def behind_palm(points_cam: Arr, view: View, prof: HandProfile) -> Arr:
    """(k,) bool: the camera segment to each point crosses a face of the palm slab before the point."""
    return PalmSlab(prof).behind(points_cam, view)


class PalmSlab:
    """The palm slab of one profile (its outline polygon's edges and the two faces' heights), prepared
    once so the per-frame test (:meth:`behind`) runs both faces in one vectorised pass."""

    def __init__(self, prof: HandProfile) -> None:
        poly = np.asarray(prof.palm.outline_mm, dtype=float)
        if prof.hand == "left":
            poly = poly * [-1.0, 1.0]
        self._x1, self._y1 = poly[:, 0][None], poly[:, 1][None]
        self._x2, self._y2 = np.roll(poly[:, 0], -1)[None], np.roll(poly[:, 1], -1)[None]
        self._dx = self._x2 - self._x1
        self._dy = self._y2 - self._y1
        self._z = np.array([prof.palm.back_z_mm, prof.palm.back_z_mm - prof.palm.thickness_mm])  # (2,) faces

    def _in_polygon(self, x: Arr, y: Arr) -> Arr:
        """(k,) bool, crossing-number test of points with (k, 1) coordinates x, y in the outline."""
        crosses = (self._y1 > y) != (self._y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = self._x1 + (y - self._y1) * self._dx / self._dy
        return (np.sum(crosses & (x < xint), axis=1) % 2) == 1

    def behind(self, points_cam: Arr, view: View) -> Arr:
        """(k,) bool: as :func:`behind_palm` (the same arithmetic, both faces at once)."""
        pts = np.atleast_2d(points_cam)
        rot = view.rotation
        o_h = -rot.T @ view.position_mm  # camera centre in the hand frame
        p_h = (pts - view.position_mm) @ rot  # points in the hand frame
        k = pts.shape[0]
        dz = (p_h[:, 2] - o_h[2])[:, None]  # (k, 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (self._z[None] - o_h[2]) / dz  # (k, 2): where the segment meets each face
        hx = o_h[0] + s * (p_h[:, 0:1] - o_h[0])
        hy = o_h[1] + s * (p_h[:, 1:2] - o_h[1])
        ok = np.isfinite(s) & (s > 0) & (s < 1.0 - 1e-9)
        hx, hy = np.where(ok, hx, 0.0), np.where(ok, hy, 0.0)
        inside = self._in_polygon(hx.reshape(-1, 1), hy.reshape(-1, 1)).reshape(k, 2)
        return np.any(ok & inside, axis=1)

    def behind_hand(self, p_h: Arr, o_h: Arr) -> Arr:
        """(k,) bool: :meth:`behind` for points ``p_h`` (k, 3) and camera centres ``o_h`` (k, 3) or (1, 3), both
        already in the hand frame (a camera centre per point: several views in one call). The caller
        suppresses floating-point warnings."""
        oz = o_h[:, 2:3]
        s = (self._z[None] - oz) / (p_h[:, 2:3] - oz)  # (k, 2): where the segment meets each face
        hx = o_h[:, 0:1] + s * (p_h[:, 0:1] - o_h[:, 0:1])
        hy = o_h[:, 1:2] + s * (p_h[:, 1:2] - o_h[:, 1:2])
        ok = np.isfinite(s) & (s > 0) & (s < 1.0 - 1e-9)
        x, y = np.where(ok, hx, 0.0).reshape(-1, 1), np.where(ok, hy, 0.0).reshape(-1, 1)
        crosses = (self._y1 > y) != (self._y2 > y)
        xint = self._x1 + (y - self._y1) * self._dx / self._dy
        inside = ((crosses & (x < xint)).sum(axis=1) % 2 == 1).reshape(-1, 2)
        return (ok & inside).any(axis=1)


class _Part(NamedTuple):
    """Tips to test (k, 3) camera frame, their occluder axes ``a``, ``b`` (k, m, 3) and radii (k, m) mm."""

    tips: Arr
    a: Arr
    b: Arr
    radius: Arr
    view: View


class ShadowModel:
    """Table 2.5 for one profile and camera; stateless (the caller supplies both frames' views)."""

    def __init__(self, prof: HandProfile, camera: CameraProfile, geom: HandGeometry | None = None,
                 ik: IkSolver | None = None, settings: ShadowSettings | None = None) -> None:
        self.prof = prof
        self.geom = geom or HandGeometry.from_profile(prof)
        self.limits = JointLimits.from_profile(prof)
        self.cfg = settings or prof.temporal.shadow
        k = camera.intrinsics
        self.intr = (k.fx, k.fy, k.cx, k.cy)
        if ik is None:
            from glovedrv.ik.points import PointIk

            ik = PointIk(prof, self.geom)  # the visible-tip IK's closed-form solvers, to a hand-frame point
        self.ik = ik
        # per finger row: the capsule indices (row, link) of the occluders, in a flat 15-capsule layout
        self._others = [np.array([q * 3 + d for q in range(5) if q != r for d in range(3)]) for r in range(5)]
        self._radii = self.geom.radii.reshape(15) + self.cfg.margin_mm
        self._palm = PalmSlab(prof)
        self._fk = HandFk(self.geom)
        # per row: the occluders its tip is tested against (the other fingers, + its own proximal phalanx)
        own = self.cfg.own_finger
        self._occ = np.array([[*self._others[r], *([r * 3] if own else [])] for r in range(5)])  # (5, 12 | 13)
        self._occ_radii = self._radii[self._occ]

    # ------------------------------------------------------------ inside / outside

    def joints_of(self, *views: View) -> list[Arr]:
        """:meth:`View.joints` of several views, with one forward-kinematics call for those not cached yet."""
        key = id(self.geom)
        todo = list({id(v): v for v in views if key not in v._cache}.values())
        if len(todo) == 1:  # the same points as forward(), with fewer numpy calls
            v = todo[0]
            v._cache[key] = self._fk.hand(np.asarray(v.pose_deg, dtype=float)) @ v.rotation.T + v.position_mm
        elif todo:
            hand = forward(np.stack([v.pose_deg for v in todo]), self.geom)  # (n, 5, 4, 3) hand frame
            for v, h in zip(todo, hand, strict=True):
                v._cache[key] = h @ v.rotation.T + v.position_mm
        return [v._cache[key] for v in views]

    def _hits(self, parts: Sequence[_Part]) -> Arr:
        """(k,) bool over the tips of every part, in order: capsule test against each tip's axes, and the
        palm slab if configured (in each part's view's hand frame) -- one vectorised pass."""
        tips = np.concatenate([p.tips for p in parts]) if len(parts) > 1 else parts[0].tips
        a = np.concatenate([p.a for p in parts]) if len(parts) > 1 else parts[0].a
        b = np.concatenate([p.b for p in parts]) if len(parts) > 1 else parts[0].b
        rad = np.concatenate([p.radius for p in parts]) if len(parts) > 1 else parts[0].radius
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            hit = _segment_hits(tips, a, b, rad)
            if self.cfg.palm:  # tips and camera centres in each view's hand frame, as PalmSlab.behind
                v = parts[0].view
                if all(p.view is v for p in parts):
                    ph, oh = (tips - v.position_mm) @ v.rotation, (-v.rotation.T @ v.position_mm)[None]
                else:
                    ph = np.concatenate([(p.tips - p.view.position_mm) @ p.view.rotation for p in parts])
                    oh = np.concatenate([np.repeat((-p.view.rotation.T @ p.view.position_mm)[None], len(p.tips), 0)
                                         for p in parts])
                hit |= self._palm.behind_hand(ph, oh)
        return hit

    def _tip_part(self, r: Arr, view: View, j: Arr) -> _Part:
        """The tips of rows ``r`` of ``view`` (camera-frame joints ``j`` (5, 4, 3)) against their occluders."""
        occ = self._occ[r]  # (k, m)
        return _Part(j[r, 3], j[:, :3].reshape(15, 3)[occ], j[:, 1:].reshape(15, 3)[occ], self._occ_radii[r], view)

    def _pose_part(self, row: int, poses: Arr, view: View, j: Arr) -> _Part:
        """The tips of finger ``row`` at ``poses`` (n, 4) against the other fingers of ``view`` (joints ``j``)
        and, if configured, the candidate's own proximal phalanx."""
        own = view.finger(self.geom, row, poses)  # (n, 4, 3)
        n = own.shape[0]
        occ = self._occ[row]
        a = np.repeat(j[:, :3].reshape(15, 3)[occ][None], n, axis=0)
        b = np.repeat(j[:, 1:].reshape(15, 3)[occ][None], n, axis=0)
        if self.cfg.own_finger:  # the candidate's own proximal phalanx, not the view's
            a[:, -1], b[:, -1] = own[:, 0], own[:, 1]
        return _Part(own[:, 3], a, b, np.repeat(self._occ_radii[row][None], n, axis=0), view)

    def tips_inside_views(self, rows: Sequence[int], views: Sequence[View]) -> list[Arr]:
        """:meth:`tips_inside` of the same ``rows`` in several views, in one vectorised pass."""
        r = np.asarray(rows, dtype=int)
        k = len(r)
        if not k:
            return [np.zeros(0, dtype=bool) for _ in views]
        hit = self._hits([self._tip_part(r, v, j) for v, j in zip(views, self.joints_of(*views), strict=True)])
        return [hit[i * k:(i + 1) * k] for i in range(len(views))]

    def tips_inside(self, rows: Sequence[int], view: View) -> Arr:
        """(len(rows),) bool: the tips of fingers ``rows`` of ``view.pose_deg`` are in the shadow space of
        the other fingers (own proximal phalanx / palm if configured)."""
        return self.tips_inside_views(rows, [view])[0]

    def inside_many(self, groups: Sequence[tuple[int, Arr]], view: View) -> list[Arr]:
        """:meth:`inside` of several ``(row, finger_poses (k, 4))`` groups, in one vectorised pass."""
        if not groups:
            return []
        j = self.joints_of(view)[0]
        hit = self._hits([self._pose_part(row, poses, view, j) for row, poses in groups])
        return np.split(hit, np.cumsum([len(p) for _, p in groups])[:-1])

    def inside(self, row: int, finger_poses: Arr, view: View) -> Arr:
        """(k,) bool: the tip of finger ``row`` at each of ``finger_poses`` (k, 4) is in the shadow space of
        ``view`` (the other fingers as in ``view.pose_deg``)."""
        return self.inside_many([(row, np.atleast_2d(np.asarray(finger_poses, dtype=float)))], view)[0]

    # ------------------------------------------------------------ Table 2.5

    def step_many(self, fits: dict[int, ContinuationFit], t_now_s: float, t_prev_s: float, now: View, prev: View,
                  motion_start_deg: dict[int, Arr], prev_inside: Arr | None = None) -> dict[int, ShadowResult]:
        """Table 2.5 for several hidden fingers at once.

        ``now.pose_deg`` holds every finger's pose this frame with the hidden ones at their continuation
        estimate (the fits evaluated at ``t_now_s``); ``prev.pose_deg`` the previous frame's output;
        ``motion_start_deg[row]`` (4,) the finger's pose at the start of its history window.
        ``prev_inside``: optionally ``tips_inside(range(5), prev)`` computed beforehand (5,) bool (the
        strategies' ``after_frame``); the answers are the same with or without it.
        """
        rows = list(fits)
        if not rows:
            return {}
        lim = self.limits
        prev_all = lim.clamp(prev.pose_deg)  # = clamp_finger of each row
        if type(self).tips_inside is ShadowModel.tips_inside and type(self).inside is ShadowModel.inside:
            in_now, in_prev, oks, cands = self._tests_fused(rows, fits, t_now_s, t_prev_s, now, prev, prev_inside)
        else:  # a subclass redefines the tests: call them one by one
            in_now = self.tips_inside(rows, now).tolist()
            in_prev = [bool(prev_inside[r]) for r in rows] if prev_inside is not None else \
                self.tips_inside(rows, prev).tolist()
            cands, oks = {}, {}
            for k, r in enumerate(rows):
                if not in_now[k]:
                    t = fits[r].times_s[::-1] if in_prev[k] else t_prev_s - (t_now_s - t_prev_s)
                    cands[r] = np.atleast_2d(lim.clamp_finger(r, fits[r].evaluate(t)))
                    oks[r] = self.inside(r, cands[r], now).tolist()
        out: dict[int, ShadowResult] = {}
        for k, r in enumerate(rows):
            prev_pose = prev_all[r].copy()
            if in_now[k] and in_prev[k]:  # pattern 1: moving inside, or stopped
                e, p = now.pose_deg[r].tolist(), prev_pose.tolist()
                m = np.asarray(motion_start_deg[r], dtype=float).tolist()
                dot = sum((e[c] - p[c]) * (p[c] - m[c]) for c in (PAIR_X, SIDE, PAIR_Y))
                out[r] = ShadowResult(prev_pose, 1, "keep") if dot < 0.0 else \
                    ShadowResult(now.pose_deg[r].copy(), 1, "estimate")
            elif in_now[k]:  # pattern 2: follows the polynomial
                out[r] = ShadowResult(now.pose_deg[r].copy(), 2, "estimate")
            elif in_prev[k]:  # pattern 3: slowed or stopped -> latest history time whose tip is inside
                ok = oks[r]
                out[r] = ShadowResult(cands[r][ok.index(True)], 3, "history") if True in ok else \
                    ShadowResult(prev_pose, 3, "keep")
            elif oks[r][0]:  # pattern 4: reversing, or the motion changed
                out[r] = ShadowResult(cands[r][0], 4, "reverse")
            elif not self.cfg.ray_projection:  # beyond the thesis: hidden for a reason no shadow explains
                out[r] = ShadowResult(prev_pose, 4, "keep")  # (marker turned away, a missed detection)
            else:
                ray = self.ray_projection(r, prev_pose, now, prev)
                out[r] = ShadowResult(ray, 4, "ray") if ray is not None else ShadowResult(prev_pose, 4, "left_image")
        return out

    def _tests_fused(self, rows: list[int], fits: dict[int, ContinuationFit], t_now_s: float, t_prev_s: float,
                     now: View, prev: View, prev_inside: Arr | None
                     ) -> tuple[list[bool], list[bool], dict[int, Arr], dict[int, Arr]]:
        """Every inside / outside test :meth:`step_many` may need, in one vectorised pass: the tips now and
        before, and per finger its pattern 3 candidates (the history times, newest first) and its pattern 4
        one (tn-1 - Δtn), whichever pattern it turns out to be in. Returns ``(in_now, in_prev, oks, cands)``
        with ``cands[row]`` the clamped candidate poses its pattern uses ((n, 4) for pattern 3, (1, 4) for 4)
        and ``oks[row]`` which of them are inside."""
        lim = self.limits
        r = np.asarray(rows, dtype=int)
        k = len(rows)
        with_prev = prev_inside is None
        jn, *jp = self.joints_of(now, prev) if with_prev else self.joints_of(now)
        parts = [self._tip_part(r, now, jn)]
        t_back = t_prev_s - (t_now_s - t_prev_s)
        cands = {}
        for q in rows:  # pattern 3 candidates, then pattern 4's: one evaluation, one clamp
            fit = fits[q]
            cands[q] = lim.clamp_finger(q, fit.evaluate(np.append(fit.times_s[::-1], t_back)))
            parts.append(self._pose_part(q, cands[q], now, jn))
        if with_prev:  # last: the parts of one view stay together
            parts.append(self._tip_part(r, prev, jp[0]))
        hit = self._hits(parts).tolist()
        in_now = hit[:k]
        in_prev = hit[-k:] if with_prev else [bool(prev_inside[q]) for q in rows]
        oks, i = {}, k
        for j, q in enumerate(rows):  # keep what the finger's pattern uses: 3 -> the history times, 4 -> back
            n = len(cands[q])
            sl = slice(0, n - 1) if in_prev[j] else slice(n - 1, n)
            oks[q], cands[q] = hit[i:i + n][sl], cands[q][sl]
            i += n
        return in_now, in_prev, oks, cands

    def step(self, row: int, fit: ContinuationFit, t_now_s: float, t_prev_s: float, now: View, prev: View,
             motion_start_deg: Arr) -> ShadowResult:
        """Table 2.5 for one hidden finger ``row``; ``now.pose_deg[row]`` is replaced by the fit at ``t_now_s``."""
        pose = now.pose_deg.copy()
        pose[row] = self.limits.clamp_finger(row, fit.evaluate(t_now_s))
        return self.step_many({row: fit}, t_now_s, t_prev_s, View(pose, now.rotation, now.position_mm), prev,
                              {row: motion_start_deg})[row]

    def ray_projection(self, row: int, prev_finger_deg: Arr, now: View, prev: View) -> Arr | None:
        """Pattern 4's nearest-phalanx ray projection; None when no phalanx gives an IK fit ("left the image")."""
        f_prev = prev.finger(self.geom, row, prev_finger_deg)[0, 3]  # F(n-1), camera frame
        caps = capsules(now.joints(self.geom), self.geom, row)
        centres = caps.centres  # P_kdc
        uv = project(np.vstack([f_prev[None], centres]), *self.intr)
        order = np.argsort(np.linalg.norm(uv[1:] - uv[0], axis=1), kind="stable")
        v = centres[order]  # rays L = C + t v from the camera centre C = 0 toward each P_kdc, nearest first
        t = (v @ f_prev) / np.einsum("ij,ij->i", v, v)
        q_cam = t[:, None] * v
        q_hand = (q_cam - now.position_mm) @ now.rotation  # = R^T (q - p)
        solve_many = getattr(self.ik, "solve_many", None)
        if solve_many is not None:
            sols = np.asarray(solve_many(row, q_hand), dtype=float)
        else:
            sols = np.array([s if (s := self.ik(row, q)) is not None else np.full(4, np.nan) for q in q_hand])
        ok = np.all(np.isfinite(sols), axis=1)
        if not np.any(ok):
            return None
        sols = self.limits.clamp_finger(row, np.where(ok[:, None], sols, 0.0))
        tips = now.finger(self.geom, row, sols)[:, 3]
        good = ok & (np.linalg.norm(tips - q_cam, axis=1) <= self.cfg.ik_accept_mm)
        return sols[int(np.argmax(good))] if np.any(good) else None
