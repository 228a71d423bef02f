"""Per-finger evidence for hidden fingers: the hand outline read in the hand frame (policy ``best``).

The tables and the posture prior read the silhouette as a whole (area, hull perimeter, aspect), so
every hidden finger is inferred from the same few numbers. The marker gives the hand's pose, so the
outline can be read in metric hand coordinates instead: the front end back-projects the outline onto
the back-of-hand plane and measures, per long finger, how far it reaches past that finger's knuckle
inside the finger's strip across the hand (``Features.finger_reach_mm``,
:func:`glovedrv.features.outline.finger_reach`). An open finger reaches its length; a curled one
only its PIP knuckle, about ``L3 cos(MP)`` plus the finger's radius -- each finger its own number.

**Model.** :class:`OutlineModel` predicts that reading for a whole-hand pose: every finger's
capsules, sampled along each segment, seen from the camera onto the same plane (radius scaled alike);
a sector's reach is the highest point of any capsule overlapping its strip -- so a thumb lying across
the fingers, or a spread neighbour, is part of the prediction, not mistaken for the finger.

**Hand size.** On frames where a finger's tip is seen and solved by IK and its own capsules make its
strip's reading, the ratio measured / predicted is recorded (the median of the last ``window``, per
finger; the median over all fingers until a finger has ``min_samples``): a hand larger than its
profile reads larger at every pose, so dividing by that ratio keeps a larger hand from being read as
more open. Without any sample the ratio is 1.

**Refinement.** For each hidden long finger the stale group answered (posture prior / tables), the
answer becomes the posterior mean over a fixed set of whole-finger candidates (MP x PIP over their
ranges x DIP / PIP over real hands' 0.2-1.0): likelihood ``exp(-((predicted - measured / ratio) /
sigma_mm)^2 / 2)`` with the other fingers at their answers (a hidden thumb's reach into a strip may
or may not be there: the closer prediction counts), prior a mixture of a Gaussian about the answer
in MP and PIP and a clenched finger (real hands' tight fist), the clench's share 0.45 (optionally rising
toward 1 when the long fingers' answers average PIP past ~76: ``clench_from_pip_deg``). DIP / PIP is flat
over the candidates or, for a finger whose coupling the profile holds (calibrated in setup), about that
ratio.

**The hand's hypotheses.** A clench is the whole hand's, so the refined fingers are weighed together:
either the hand's hidden fingers may clench (each with the share above) or none does (the Gaussian
alone). Each finger's reading gives the two its marginal likelihoods (the sums of the prior-weighted
likelihoods over the candidates); the product over the refined fingers and even prior odds
(``fist_hypothesis``) give the hand's posterior, and each finger's answer is the two posterior means
mixed by it. Curled fingers beside half-bent ones (a ball grasp) lose the clench's pull; four fingers
read at their knuckles keep it. The readings cannot tell a tight fist from a loose one (their masks are
the same): both keep the share.

The answer keeps its strategy's ``source``; ``extra["outline_move_deg"]`` says how far it moved
(MP, PIP, DIP).
Each hidden finger gets its own flexion; DIP and MP are not fixed ratios of PIP.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.features.aruco import camera_matrix
from glovedrv.features.outline import FingerSectors, plane_points
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.joints import DIP, MP_ABD
from glovedrv.kinematics import HandFk, HandGeometry, flexion_plane, flexion_plane_axes
from glovedrv.limits import JointLimits
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.synergy import dip_ratios, own_dip_ratios
from glovedrv.temporal.util import fast_replace

log = logging.getLogger(__name__)

Arr = npt.NDArray[np.float64]

# OutlineModel's 7 points of a finger (base, PIP, DIP, tip, then the segments' midpoints): those DIP moves
_PROXIMAL = (0, 1, 2, 4, 5)
_DISTAL = (3, 6)



@dataclass(frozen=True)
class OutlineSettings:
    sigma_mm: float = 3.0  # the reading's scatter (segmentation, blur, model error)
    grid_steps: int = 9  # candidate postures: MP over its range times PIP over its range, this many steps each ...
    dip_ratios: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8, 1.0)  # ... times DIP / PIP over real hands' range
    # the prior's first component: the stale group's answer (MP, PIP), this wide; DIP / PIP uniform over
    # dip_ratios, or about the finger's own calibrated coupling (profile ``coupling``) this wide
    sigma_prior_mp_deg: float = 40.0
    sigma_prior_pip_deg: float = 10.0
    sigma_coupling: float = 0.1
    # the second component: a clenched finger (real hands' tight fist: MP 60-90, PIP 95-110, DIP 40-75) -- a
    # finger curled so far that its reading is its knuckle is often clenched. A clench is the whole hand's: its
    # share rises from clench_share_min to clench_share along a logistic (centre, width) in the mean PIP of the
    # four long fingers' answers, so a fist leans to it and a curled finger beside extended or half-bent ones
    # (scissors, a ball grasp) keeps the flat share; clench_from_pip_deg None (the default): always
    # clench_share_min. 76 / 4 reads tight fists better but a loose fist (PIP 80) as tight (docs/temporal.md)
    # clench_share_min 0.45 (with the hand's hypotheses; development seeds): the loose fist of the two-hands demo
    # (MP 78, PIP 80), whose mask is a tight fist's, reads its PIP 14.5 off; 0.6 would read it 15.6 off
    clench_share_min: float = 0.45
    clench_share: float = 1.0
    clench_from_pip_deg: float | None = None
    clench_width_deg: float = 4.0
    clench_deg: tuple[float, float, float] = (75.0, 100.0, 57.5)  # MP, PIP, DIP centre ...
    clench_sigma_deg: tuple[float, float, float] = (9.0, 6.0, 10.0)  # ... and spread
    # prior probability of the hand's "its hidden fingers may clench" hypothesis against "none clenches" (module
    # docstring); None: no hand hypotheses, each finger's mixture alone
    fist_hypothesis: float | None = 0.5
    # a hidden thumb's answer is a guess: a strip it would reach into may be explained by it or not
    uncertain_thumb: bool = True
    max_ratio: float = 1.25  # a calibration ratio beyond 1/this .. this is not recorded
    window: int = 15
    min_samples: int = 3
    own_margin_mm: float = 3.0  # a calibration sample needs the finger's own capsules this far above the others
    min_reach_mm: float = 15.0
    calibrate_every: int = 3  # with min_samples per finger, calibrate on every this many-th frame only
    border_px: float = 40.0  # no calibration from a finger whose tip pixel is this near the mask's border contact
    # the last frame's moves are reused while answers, reading and marker pose stay within these of its inputs
    memo_deg: float = 1.5
    memo_mm: float = 1.0
    memo_rotation: float = 0.01  # largest change of a rotation-matrix element (~0.6 deg)

    def __post_init__(self) -> None:
        p = self.fist_hypothesis
        if p is not None and not 0.0 < p < 1.0:
            raise ValueError(f"OutlineSettings.fist_hypothesis must be None or between 0 and 1 (exclusive), not {p}")


class OutlineModel:
    """The predicted per-strip reach of a hand pose (what :func:`finger_reach` would read).

    Each finger is its joints and its segments' midpoints (7 points), each a sphere of the capsule's
    radius there; seen from the camera onto the back-of-hand plane, a sphere overlapping a strip reaches
    its centre plus its half-chord there.
    """

    def __init__(self, hand: HandProfile) -> None:
        self.geom = g = HandGeometry.from_profile(hand)
        self.sectors = FingerSectors.from_profile(hand)
        seg = np.asarray(g.radii, dtype=float)  # (5, 3)
        joint = np.column_stack([seg[:, 0], np.maximum(seg[:, 0], seg[:, 1]), np.maximum(seg[:, 1], seg[:, 2]),
                                 seg[:, 2]])
        self.radii = np.column_stack([joint, seg])  # (5, 7): joints, then midpoints
        self.fk = HandFk(g)
        self._rb = np.asarray(g.base_rot, dtype=float)  # (5, 3, 3)
        self._base = np.asarray(g.base_pos, dtype=float)
        self._len = np.asarray(g.lengths, dtype=float)
        self._sign = np.array([-1.0 if g.mirror else 1.0, 1.0, 1.0])

    @staticmethod
    def _points(joints: Arr) -> Arr:
        """(..., 4, 3) joints -> (..., 7, 3) joints and segment midpoints."""
        return np.concatenate([joints, 0.5 * (joints[..., :3, :] + joints[..., 1:, :])], axis=-2)

    def flexion_plane(self, rows: Sequence[int], angles_deg: Arr, midpoints: bool = False) -> tuple[Arr, Arr]:
        """:func:`glovedrv.kinematics.flexion_plane` of (R, n, 4) angles of long fingers ``rows``: (u, v), each
        (R, n, 3), or (R, n, 7) with ``midpoints`` (in the order of :meth:`_points`)."""
        return flexion_plane(self._len[np.asarray(rows)][:, None, :], angles_deg, midpoints)

    def reach_in_plane(self, rows: Sequence[int], u: Arr, v: Arr, abd_deg: Arr, rotation: Arr,
                       position_mm: Arr, points: Sequence[int] = tuple(range(7))) -> Arr:
        """:meth:`flexion_plane` points with midpoints, (R, n, 7) each, and abduction (R, n) or (R, 1) -> (R, n)
        each candidate's reach into its own strip (the per-frame work of a fixed candidate set). ``points``:
        which of the 7 the arrays hold (their last axis), in that order."""
        rows_a = np.asarray(rows)
        du, dv = flexion_plane_axes(self._rb[rows_a], abd_deg)
        b = self._base[rows_a]
        xyz = [self._sign[k] * (b[:, None, None, k] + u * du[..., k:k + 1] + v * dv[..., k:k + 1]) for k in range(3)]
        x, y, s = self._plane_xyz(*xyz, rotation, position_mm)
        return self._top(x, y, s * self.radii[rows_a][:, None, list(points)], rows_a[:, None, None])

    def _plane(self, pts: Arr, rotation: Arr, position_mm: Arr) -> tuple[Arr, Arr, Arr]:
        """(..., 3) hand-frame points -> their (x, y) on the back-of-hand plane seen from the camera, and the
        scale s (plane / point distance from the camera) of each."""
        return self._plane_xyz(pts[..., 0], pts[..., 1], pts[..., 2], rotation, position_mm)

    @staticmethod
    def _plane_xyz(px: Arr, py: Arr, pz: Arr, rotation: Arr, position_mm: Arr) -> tuple[Arr, Arr, Arr]:
        """:meth:`_plane` of points given as their x, y, z arrays."""
        c = -(np.asarray(rotation).T @ np.asarray(position_mm))
        dz = c[2] - pz
        s = np.where(dz > 1e-6, c[2] / np.where(dz > 1e-6, dz, 1.0), np.nan)
        return c[0] + s * (px - c[0]), c[1] + s * (py - c[1]), s

    def _top(self, x: Arr, y: Arr, rho: Arr, row: Arr) -> Arr:
        """Spheres at plane points (x, y) with plane radii ``rho`` -> the farthest reach into the strips of
        ``row`` (broadcast against the points' leading axes), over the last axis."""
        sec = self.sectors
        d, b, w = sec.dir_xy[row], sec.base_mm[row], sec.half_width_mm[row]
        rx, ry = x - b[..., 0], y - b[..., 1]
        along = rx * d[..., 0] + ry * d[..., 1]
        dx = np.maximum(np.abs(rx * d[..., 1] - ry * d[..., 0]) - w, 0.0)
        h2 = rho * rho - dx * dx
        top = np.where(h2 > 0, along + np.sqrt(np.maximum(h2, 0.0)), -np.inf)
        return np.where(np.isnan(top), -np.inf, top).max(axis=-1)

    def hand_reach(self, angles_deg: Arr, rotation: Arr, position_mm: Arr) -> Arr:
        """(5, 4) angles of the whole hand -> (5, 5): each finger's (row) reach into each strip (column;
        -inf where it does not overlap the strip, the thumb's column always)."""
        pts = self._points(self.fk.hand(np.asarray(angles_deg, dtype=float)))  # (5, 7, 3)
        x, y, s = self._plane(pts, rotation, position_mm)
        out = np.full((5, 5), -np.inf)
        strips = np.arange(1, 5)[:, None, None]  # (4, 1, 1) against (1, 5, 7)
        out[:, 1:] = self._top(x[None], y[None], (s * self.radii)[None], strips).T
        return out

    def own_reach(self, rows: Sequence[int], angles_deg: Arr, rotation: Arr, position_mm: Arr) -> Arr:
        """(R, n, 4) candidate angles of long fingers ``rows`` -> (R, n) each one's reach into its own strip."""
        t = np.asarray(angles_deg, dtype=float)
        return self.reach_in_plane(rows, *self.flexion_plane(rows, t, midpoints=True), t[..., 1], rotation,
                                   position_mm)


class OutlineStrategy:
    """A refiner (the combiner's ``refine`` step): moves stale hidden long fingers to match the outline."""

    name = "outline"

    def __init__(self, hand: HandProfile, camera: CameraProfile, settings: OutlineSettings | None = None) -> None:
        self.hand, self.camera = hand, camera
        self._k: dict[int, Arr] = {}
        self.settings = settings or OutlineSettings()
        self.model = OutlineModel(hand)
        self.limits = JointLimits.from_profile(hand)
        self.postures = self._postures()
        # the candidates' points in their flexion planes: fixed, only the abduction (the plane) changes per frame
        u, v = self.model.flexion_plane([1, 2, 3, 4], self.postures, midpoints=True)
        k = len(self.settings.dip_ratios)  # candidates differing only in DIP are neighbours: share the rest
        self._near = (u[:, ::k][..., _PROXIMAL], v[:, ::k][..., _PROXIMAL])
        self._far = (u[..., _DISTAL], v[..., _DISTAL])
        self._fixed_prior = self._ratio_prior(hand)
        self._clench = self._clench_prior(hand)
        self.reset()

    def _postures(self) -> Arr:
        """(4, n, 4) the candidate postures of each long finger (abduction 0; the answer's, per frame)."""
        s = self.settings
        lo, hi = self.limits.lo[1:], self.limits.hi[1:]
        out = []
        for r in range(4):
            mp, pip, k = np.meshgrid(np.linspace(lo[r, 0], hi[r, 0], s.grid_steps),
                                     np.linspace(lo[r, 2], hi[r, 2], s.grid_steps), np.asarray(s.dip_ratios),
                                     indexing="ij")
            c = np.zeros((mp.size, 4))
            c[:, 0], c[:, 2] = mp.ravel(), pip.ravel()
            c[:, 3] = self.limits.clip_joint(r + 1, DIP, k.ravel() * pip.ravel())
            out.append(c)
        return np.stack(out)

    def _ratio_prior(self, hand: HandProfile) -> Arr:
        """(4, n) log prior of each candidate's DIP / PIP: flat over ``dip_ratios``, or, for a finger with its
        own coupling in the profile (calibrated in setup), a Gaussian about its ``dip_from_pip``."""
        s = self.settings
        k = np.repeat(np.asarray(s.dip_ratios, dtype=float)[None], s.grid_steps * s.grid_steps, axis=0).ravel()
        out = np.zeros((4, k.size))
        own = dip_ratios(hand)
        for j, has in enumerate(own_dip_ratios(hand)):
            if has:
                out[j] = -0.5 * ((k - own[j]) / s.sigma_coupling) ** 2
        return out

    def _clench_prior(self, hand: HandProfile) -> Arr:
        """(4, n) the clenched component's weights; a finger with its own coupling clenches with its DIP / PIP."""
        s = self.settings
        c = np.repeat(np.asarray(s.clench_deg, dtype=float)[None], 4, axis=0)
        own = dip_ratios(hand)
        for j, has in enumerate(own_dip_ratios(hand)):
            if has:
                c[j, 2] = own[j] * c[j, 1]
        q = (((self.postures[..., [0, 2, 3]] - c[:, None, :]) / np.asarray(s.clench_sigma_deg)) ** 2).sum(axis=-1)
        return _normalised(-0.5 * q)

    def _posterior(self, rows: list[int], start: Arr, target: Arr, other: Arr, cut: Arr, rot: Arr, pos: Arr,
                   other_sure: Arr | None, hand_pip_deg: float) -> Arr:
        """(R, 4) posterior-mean postures of fingers ``rows`` from ``start`` (R, 4): the reading's likelihood over
        the candidate postures times the prior (module docstring; ``hand_pip_deg``: the long fingers' mean
        answered PIP, :meth:`clench_weight`). Where ``cut`` (R,) the reading is a lower
        bound only (the strip runs into the image border: the hand reaches at least that far)."""
        s = self.settings
        r_a = np.asarray(rows)
        cand = self.postures[r_a - 1].copy()
        cand[..., MP_ABD] = start[:, None, MP_ABD]
        abd, i = start[:, None, MP_ABD], r_a - 1
        near = self.model.reach_in_plane(rows, self._near[0][i], self._near[1][i], abd, rot, pos, _PROXIMAL)
        own = np.maximum(np.repeat(near, len(s.dip_ratios), axis=1),
                         self.model.reach_in_plane(rows, self._far[0][i], self._far[1][i], abd, rot, pos, _DISTAL))
        miss = np.maximum(own, other[:, None]) - target[:, None]
        miss = np.where(cut[:, None], np.minimum(miss, 0.0), miss)
        if other_sure is not None:  # either hypothesis: the uncertain finger reaches into the strip, or not
            m2 = np.maximum(own, other_sure[:, None]) - target[:, None]
            m2 = np.where(cut[:, None], np.minimum(m2, 0.0), m2)
            miss = np.where(np.abs(m2) < np.abs(miss), m2, miss)
        q = ((cand[..., 0] - start[:, None, 0]) / s.sigma_prior_mp_deg) ** 2 \
            + ((cand[..., 2] - start[:, None, 2]) / s.sigma_prior_pip_deg) ** 2
        share = self.clench_weight(hand_pip_deg)
        lik = np.exp(-0.5 * (miss / s.sigma_mm) ** 2)
        w_free = _normalised(self._fixed_prior[r_a - 1] - 0.5 * q) * lik  # (R, n) each component's weights
        w_clench = self._clench[r_a - 1] * lik
        w = (1 - share) * w_free + share * w_clench
        mean = (w[..., None] * cand).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-300)[:, None]
        if s.fist_hypothesis is None:
            return mean
        # the hand's two hypotheses: its hidden fingers may clench (each with ``share``), or none does
        l_free, l_clench = w_free.sum(axis=1), w_clench.sum(axis=1)
        ok = l_free > 1e-300
        bf = np.where(ok, (1 - share) + share * l_clench / np.where(ok, l_free, 1.0), 1.0)
        log_odds = math.log(s.fist_hypothesis / (1 - s.fist_hypothesis)) + float(np.log(np.maximum(bf, 1e-300)).sum())
        p_fist = 1.0 / (1.0 + math.exp(-max(-50.0, min(50.0, log_odds))))
        free = (w_free[..., None] * cand).sum(axis=1) / np.maximum(l_free, 1e-300)[:, None]
        return p_fist * mean + (1 - p_fist) * np.where(ok[:, None], free, mean)

    def clench_weight(self, hand_pip_deg: float) -> float:
        """The clenched component's share of the prior when the long fingers' answers average PIP
        ``hand_pip_deg``."""
        s = self.settings
        if s.clench_from_pip_deg is None or not math.isfinite(hand_pip_deg):
            return s.clench_share_min
        z = max(-50.0, min(50.0, (hand_pip_deg - s.clench_from_pip_deg) / s.clench_width_deg))
        rise = 1.0 / (1.0 + math.exp(-z))
        return s.clench_share_min + (s.clench_share - s.clench_share_min) * rise

    def _near_border(self, border: Arr | None, tip_px: Arr) -> bool:
        """The finger's outline may be cut by the image border (a reading that says nothing of its length)."""
        if border is None or len(border) == 0:
            return False
        return bool((((border - tip_px) ** 2).sum(axis=1) < self.settings.border_px ** 2).any())

    def cut_strips(self, ctx: EstimationContext) -> set[int]:
        """Long fingers whose strip runs into the image border (the mask touches the border there): their
        reading is cut, not a flexion."""
        f = ctx.features
        border = f.mask_border_px
        if border is None or len(border) == 0 or f.marker is None:
            return set()
        w = f.image_size[0]
        k = self._k.get(w)
        if k is None:
            k = self._k[w] = camera_matrix(self.camera, w)
        xy = plane_points(border, f.marker.rotation, f.marker.position_mm, k[0, 0], k[1, 1], k[0, 2], k[1, 2])
        xy = xy[np.isfinite(xy[:, 0])]
        sec = self.model.sectors
        out = set()
        for r in range(1, 5):
            along, across = sec.along_across(xy, r)
            if ((np.abs(across) < sec.half_width_mm[r]) & (along > 0)).any():
                out.add(r)
        return out

    def reset(self) -> None:
        self._ratios: list[deque[float]] = [deque(maxlen=self.settings.window) for _ in range(5)]
        self._ratio: list[float] | None = None  # ratio() of every row until the next sample
        # the last search: (rows, answers (5, 4), reading (5,), marker position, rotation, ratios, moves (R, 4))
        self._memo: tuple | None = None
        self._frame = 0

    def ratio(self, row: int) -> float:
        """Measured / predicted reach of finger ``row``'s strip (the hand's size against the profile)."""
        if self._ratio is None:
            every = [v for d in self._ratios for v in d]
            pooled = float(np.median(every)) if every else 1.0
            self._ratio = [float(np.median(d)) if len(d) >= self.settings.min_samples else pooled
                           for d in self._ratios]
        return self._ratio[row]

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        f = ctx.features
        reach = f.finger_reach_mm
        answers = ctx.answers
        if f.marker is None or reach is None or any(r not in answers for r in range(5)):
            return {}
        rot, pos = f.marker.rotation, f.marker.position_mm
        s = self.settings
        self._frame += 1
        vis = np.asarray(f.tip_visible, dtype=bool)
        seen = [r for r in range(1, 5) if vis[r] and answers[r].source == "ik" and math.isfinite(reach[r])
                and (len(self._ratios[r]) < s.min_samples or self._frame % s.calibrate_every == 0)
                and not self._near_border(f.mask_border_px, f.tips_px[r])]
        if not seen and not any(r != 0 for r in fingers):
            return {}
        cur = np.stack([np.asarray(answers[r].angles_deg, dtype=float) for r in range(5)])
        rows = [r for r in fingers if r != 0 and math.isfinite(reach[r])]
        if not seen:
            moves = self._memo_moves(rows, cur, reach, pos, rot)
            if moves is not None:  # the same inputs as the last frame, to within the reading's own scatter
                return self._answers(answers, rows, cur, moves)
        contrib = self.model.hand_reach(cur, rot, pos)  # (finger, strip)
        others = np.where(np.eye(5, dtype=bool), -np.inf, contrib).max(axis=0)  # (strip,) the other fingers' reach
        for r in seen:  # calibration from seen fingers whose own capsules make their strip's reading
            own = contrib[r, r]
            if own > max(others[r] + s.own_margin_mm, s.min_reach_mm) and 1 / s.max_ratio < reach[r] / own \
                    < s.max_ratio:
                self._ratios[r].append(float(reach[r] / own))
                self._ratio = None
        if not rows:
            self._memo = None
            return {}
        cut_rows = self.cut_strips(ctx)
        cut = np.array([r in cut_rows for r in rows])
        r_a = np.asarray(rows)
        target = np.array([reach[r] / self.ratio(r) for r in rows])
        other = others[r_a]
        start = cur[r_a]
        sure = None
        if s.uncertain_thumb and not vis[0]:
            sure = np.where(np.eye(5, dtype=bool) | (np.arange(5) == 0)[:, None], -np.inf, contrib).max(axis=0)[r_a]
        moves = self._posterior(rows, start, target, other, cut, rot, pos, sure, float(cur[1:, 2].mean())) - start
        self._memo = (tuple(rows), cur, reach.copy(), np.asarray(pos, dtype=float).copy(),
                      np.asarray(rot, dtype=float).copy(), tuple(self.ratio(r) for r in rows), moves)
        return self._answers(answers, rows, cur, moves)

    def _memo_moves(self, rows: list[int], cur: Arr, reach: Arr, pos: Arr, rot: Arr) -> Arr | None:
        """The last frame's moves when this frame's inputs are the same to within ``memo_*`` (a held pose)."""
        m = self._memo
        s = self.settings
        if m is None or m[0] != tuple(rows) or m[5] != tuple(self.ratio(r) for r in rows):
            return None
        if np.abs(m[1] - cur).max() > s.memo_deg or np.nanmax(np.abs(m[2][1:] - reach[1:])) > s.memo_mm \
                or np.abs(m[3] - pos).max() > s.memo_mm or np.abs(m[4] - rot).max() > s.memo_rotation:
            return None
        return m[6]

    def _answers(self, answers: Mapping[int, FingerAnswer], rows: list[int], cur: Arr,
                 moves: Arr) -> dict[int, FingerAnswer]:
        out: dict[int, FingerAnswer] = {}
        for i, r in enumerate(rows):
            if np.abs(moves[i]).max() < 1e-9:
                continue
            best = self.limits.clip_ranges(r, cur[r] + moves[i])
            a = answers[r]
            move = (float(moves[i, 0]), float(moves[i, 2]), float(moves[i, 3]))
            out[r] = fast_replace(a, angles_deg=best, extra={**a.extra, "outline_move_deg": move})
        return out


def _normalised(log_w: Arr) -> Arr:
    """Weights from log-weights (..., n), summing to 1 over the last axis."""
    w = np.exp(log_w - log_w.max(axis=-1, keepdims=True))
    return w / w.sum(axis=-1, keepdims=True)


@hookimpl
def glovedrv_register_occlusion_strategies(register: Register) -> None:
    """Built-in plugin: the outline refiner ``outline``, with the default :class:`OutlineSettings`."""
    register("outline", lambda ctx: OutlineStrategy(ctx.hand, ctx.camera))
