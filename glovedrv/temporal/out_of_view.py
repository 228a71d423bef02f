"""Fingers outside the image, told apart from fingers hidden by the hand.

A fingertip the front end does not detect is either **hidden** (behind the hand or another finger:
the silhouette strategies and the tables read it) or **outside the image** (the hand is near the
border, the finger reaches past it). The silhouette of a finger cut by the border says nothing about
the part beyond the border -- it only shrinks the hand's area and hull, which the tables would read as
a curling finger -- so such a finger is answered here instead.

**Which fingers are out of view.** A hidden finger is *out of view* in a frame when both hold:

1. the finger held straight (flexion 0; its last abduction if that was measured -- its tip seen, or kept
   from such an answer out of view -- else 0), placed with this frame's marker pose and
   its lengths grown by ``reach_scale`` (a hand larger than its profile), puts the tip beyond the image
   border or within ``border_margin_px`` of it -- the finger *can* reach past the border;
2. the hand mask runs off the image along it: where that straight finger's projected polyline leaves the
   image lies on a **run** of the mask's border contact (``Features.mask_border_px``: consecutive contact
   pixels along one side, split at gaps over ``run_gap_px``), to within ``run_tolerance_radii`` x the
   finger's radius in pixels plus ``contact_px`` -- or within ``spread_tolerance_radii`` x that radius
   plus ``contact_px`` when no other finger's exit point is nearer the run's middle (a spread finger whose
   abduction was never measured). A run belongs to the fingers whose exit points lie on it, and to the
   one nearest it: a curled finger next to one still running off the image is not taken for out of view
   (its exit point lies beside its neighbour's run, and the neighbour's is nearer).

Once the finger curls so far that its silhouette no longer reaches the border (the run it stood on ends,
or it moves), it is no longer out of view and the hidden-finger strategies take it in that same frame.

**The answer.** On the frame a finger goes out of view its *reference* is recorded: its previous answer
(when it has none, ``relaxed_pose_deg``: a relaxed open finger, the pose the online hand size assumes --
a hand at rest is not held at its lower limits), moved toward
the outstretched pose as far as needed for its silhouette to reach the border (a finger read curled
whose mask runs off the image is straighter than read), and the whole hand's previous answer. Each
frame out of view the finger then:

- **follows the other long fingers** (synergy): its MP, PIP and DIP move from the reference by the
  weighted mean change since the reference of the long fingers not out of view (this frame's answer of
  a visible one, the last answer of a hidden one; weight 1 / the distance between the fingers' rows);
  with no such finger it keeps the reference;
- **must still reach the border**: the visible part of the finger, from its knuckle to the border, is
  there, so its predicted reach on the back-of-hand plane
  (:meth:`glovedrv.temporal.outline.OutlineModel.own_reach`) must be at least ``1 - reach_slack`` x
  the border's distance along the finger's strip (the run's contact pixels back-projected onto that
  plane). The move is cut where the reach would fall short; and the further the full move falls short
  (relative to that target, ``off_synergy_short``: from 0 to 15 % the share taken falls from the cut to
  nothing), the less the finger is taken to move with the others (it stays out while they curl: a
  gesture, not a grasp); at 15 % or more it keeps the reference;
- **is held out with its neighbours**: it takes at most the share of an out-of-view neighbour (row +- 1)
  that is moving too (:func:`held_with_neighbours`): the middle finger beside an index that must stay out
  stays out with it, though it is long enough to reach the border curled.

Source ``out_of_view``; confidence falling by ``decay_per_frame`` per frame out of view (from the
reference answer's confidence, at least ``min_confidence``; ``outstretched_confidence`` for the
relaxed pose). ``extra``: ``frames_out_of_view``, ``border_reach_mm`` (the border's distance
along the strip), ``synergy_share`` (0 = the reference kept, 1 = the full move of the other fingers).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from glovedrv.estimation.handsize import OPEN_POSE_DEG
from glovedrv.estimation.strategy import BeyondBorder, EstimationContext, FingerAnswer
from glovedrv.features.aruco import camera_matrix
from glovedrv.features.outline import FingerSectors, plane_points
from glovedrv.geometry import project, to_camera
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.joints import DIP, FINGERS, MP_ABD, MP_FLEX, PIP
from glovedrv.kinematics import HandFk, HandGeometry
from glovedrv.limits import JointLimits
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.temporal.hold import rest_pose
from glovedrv.temporal.outline import OutlineModel
from glovedrv.temporal.util import fast_replace
from glovedrv.types import Features

log = logging.getLogger(__name__)

Arr = npt.NDArray[np.float64]

SOURCE = "out_of_view"
FLEX_COLS = (MP_FLEX, PIP, DIP)  # the joints that follow the other fingers (long fingers)
HEIGHT_SHARE = 0.5  # the parts beyond the border grow the hand's height by this share of the longest (they splay)
_STEPS = np.linspace(0.0, 1.0, 11)  # shares of a move at which the reach is checked


@dataclass(frozen=True)
class OutOfViewSettings:
    border_margin_px: float = 6.0  # a projected tip this near the border (or beyond) counts as leaving
    reach_scale: float = 1.1  # the straight finger's lengths x this for the test above (hands larger than the profile)
    run_gap_px: float = 10.0  # border contact pixels farther apart than this along a side start a new run
    run_tolerance_radii: float = 0.3  # the exit point may lie this many finger radii ...
    contact_px: float = 3.0  # ... plus this many pixels beside a run
    spread_tolerance_radii: float = 1.2  # ... or this many (+ contact_px) when no other finger's exit is nearer
    reach_model_scale: float = 1.0  # a finger's silhouette reaches this x the outline model's (silhouette completion)
    reach_slack: float = 0.1  # the finger must reach (1 - this) x the border's distance along its strip
    # a move whose reach falls short of the target by more than the first share of it is scaled down, by the
    # second or more it is not taken at all
    off_synergy_short: tuple[float, float] = (0.0, 0.15)
    synergy_share: float = 1.0  # how much of the other long fingers' move a finger out of view follows (0: none)
    outstretched_confidence: float = 0.3
    # (mp_flex, mp_abd, pip, dip) of a long finger out of view before any answer: a relaxed open finger (the pose
    # the online hand size assumes), not the outstretched limits -- a hand at rest is not held straight
    relaxed_pose_deg: tuple[float, float, float, float] = OPEN_POSE_DEG
    decay_per_frame: float = 0.97  # confidence x this per frame out of view
    min_confidence: float = 0.05


def exit_point(poly_px: Arr, width: int, height: int) -> Arr | None:
    """Where the polyline ``poly_px`` (k, 2) first leaves the image [0, w-1] x [0, h-1]; None if it never does."""
    lo, hi = np.array([0.0, 0.0]), np.array([width - 1.0, height - 1.0])
    inside = np.all((poly_px >= lo) & (poly_px <= hi), axis=1)
    if inside.all():
        return None
    k = int(np.argmin(inside)) if inside[0] else 0
    if k == 0:
        return np.clip(poly_px[0], lo, hi)  # starts outside: the nearest border point of its start
    a, b = poly_px[k - 1], poly_px[k]
    d = b - a
    t = 1.0
    for j in (0, 1):  # the largest step along a -> b that stays inside, per axis
        if d[j] > 0 and b[j] > hi[j]:
            t = min(t, (hi[j] - a[j]) / d[j])
        elif d[j] < 0 and b[j] < lo[j]:
            t = min(t, (lo[j] - a[j]) / d[j])
    return np.clip(a + max(t, 0.0) * d, lo, hi)


def contact_runs(border_px: Arr, width: int, height: int, gap_px: float) -> list[Arr]:
    """The border contact pixels ``border_px`` (k, 2) split into runs: consecutive pixels along one side of
    the image, no two neighbours farther apart than ``gap_px``. Each run (m, 2) is sorted along its side."""
    b = np.asarray(border_px, dtype=float).reshape(-1, 2)
    runs: list[Arr] = []
    used = np.zeros(len(b), dtype=bool)
    for axis, fixed in ((1, 0.0), (1, height - 1.0), (0, 0.0), (0, width - 1.0)):
        on = (np.abs(b[:, axis] - fixed) < 1.0) & ~used
        if not on.any():
            continue
        used |= on
        side = b[on]
        along = side[:, 1 - axis]
        order = np.argsort(along)
        side, along = side[order], along[order]
        cuts = np.flatnonzero(np.diff(along) > gap_px) + 1
        runs.extend(np.split(side, cuts))
    return runs


def _distance_to_run(p: Arr, run: Arr) -> float:
    """Distance from point ``p`` (2,) to the segment between a run's ends."""
    a, b = run[0], run[-1]
    d = b - a
    n = float(d @ d)
    t = 0.0 if n == 0.0 else min(max(float((p - a) @ d) / n, 0.0), 1.0)
    return float(np.hypot(*(a + t * d - p)))


@dataclass
class _Reference:
    """A finger's state when it went out of view."""

    pose_deg: Arr  # (4,) its answer then, reaching the border
    hand_deg: Arr | None  # (5, 4) the whole hand's answer then (None until a previous answer exists)
    confidence: float
    test_abduction_deg: float  # the abduction its straight pose is tested with (out_of_view)


def _trusted(state: object) -> bool:
    """Whether a previous answer's abduction was measured (its tip seen) or kept from one that was."""
    return state is not None and getattr(state, "source", None) in ("ik", SOURCE)


class OutOfViewStrategy:
    """OcclusionStrategy ``out_of_view``: hidden fingers whose tip is outside the image (module docstring)."""

    name = SOURCE

    def __init__(self, hand: HandProfile, camera: CameraProfile, settings: OutOfViewSettings | None = None) -> None:
        self.hand, self.camera = hand, camera
        self.settings = settings or OutOfViewSettings()
        geom = HandGeometry.from_profile(hand)
        self.fk = HandFk(geom)
        self.radius_mm = np.asarray(geom.radii, dtype=float)[:, 2]  # (5,) distal segment radius
        self.finger_radius_mm = np.asarray(geom.radii, dtype=float)[:, 1:].mean(axis=1)  # (5,) middle, distal
        self.outstretched = rest_pose(hand)
        self.limits = JointLimits.from_profile(hand)
        relaxed = self.outstretched.copy()  # (5, 4) the answer of a long finger out of view with no previous one
        relaxed[1:] = self.settings.relaxed_pose_deg
        self.relaxed = self.limits.clamp(relaxed)
        self.sectors = FingerSectors.from_profile(hand)
        self.outline = OutlineModel(hand)
        self._k: dict[int, Arr] = {}
        self._straight_memo: dict[tuple[float, ...] | None, Arr] = {}
        self.reset()

    def reset(self) -> None:
        self._frames_out = [0] * 5
        self._ref: list[_Reference | None] = [None] * 5

    def _intrinsics(self, width: int) -> tuple[float, float, float, float]:
        k = self._k.get(width)
        if k is None:
            k = self._k[width] = camera_matrix(self.camera, width)
        return float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])

    # ------------------------------------------------------------ which fingers

    def straight(self, abduction_deg: Arr) -> Arr:
        """(5, 4) the outstretched pose with the given per-row abductions (5,) (clamped)."""
        a = self.outstretched.copy()
        a[1:, MP_ABD] = np.asarray(abduction_deg, dtype=float)[1:]
        return self.limits.clamp(a)

    def _straight_points(self, abduction_deg: Arr | None) -> Arr:
        """(5, 4, 3) hand-frame joints of the straight fingers (lengths x ``reach_scale``); kept per abduction."""
        key = None if abduction_deg is None else tuple(np.round(np.asarray(abduction_deg, dtype=float), 3).tolist())
        got = self._straight_memo.get(key)
        if got is None:
            pts = self.fk.hand(self.straight(np.zeros(5) if abduction_deg is None else abduction_deg))
            base = pts[:, :1]
            got = base + (pts - base) * self.settings.reach_scale
            if len(self._straight_memo) >= 64:
                self._straight_memo.clear()
            self._straight_memo[key] = got
        return got

    def out_of_view(self, ctx: EstimationContext, abduction_deg: Arr | None = None) -> dict[int, Arr]:
        """The finger rows out of view in this frame, each with its border run's contact pixels (m, 2)
        nearest its exit point. ``abduction_deg`` (5,): the fingers' abductions (default 0)."""
        f = ctx.features
        border = f.mask_border_px
        if f.marker is None or border is None or len(border) == 0:
            return {}
        w, h = f.image_size
        s = self.settings
        pts = to_camera(self._straight_points(abduction_deg), f.marker.rotation, f.marker.position_mm)
        if (pts[..., 2] <= 1.0).any():
            return {}
        fx, fy, cx, cy = self._intrinsics(w)
        uv = project(pts, fx, fy, cx, cy)
        r_px = self.radius_mm * fx / np.maximum(pts[:, 3, 2], 1.0)  # (5,) the distal radius at the tip's depth
        m = s.border_margin_px
        exits: dict[int, Arr] = {}
        for r in range(5):
            tip = uv[r, 3]
            if not (tip[0] < m or tip[1] < m or tip[0] > w - 1 - m or tip[1] > h - 1 - m):
                continue
            ext = exit_point(uv[r], w, h)
            if ext is None:  # within the margin but inside: the border point nearest the tip
                ext = np.array([0.0 if tip[0] < m else (w - 1.0 if tip[0] > w - 1 - m else tip[0]),
                                0.0 if tip[1] < m else (h - 1.0 if tip[1] > h - 1 - m else tip[1])])
            exits[r] = ext
        out: dict[int, Arr] = {}
        for run in contact_runs(border, w, h, s.run_gap_px) if exits else ():
            mid = 0.5 * (run[0] + run[-1])
            gap = {r: _distance_to_run(e, run) for r, e in exits.items()}
            near = {r: g for r, g in gap.items() if g <= s.spread_tolerance_radii * r_px[r] + s.contact_px}
            if not near:
                continue
            nearest = min(near, key=lambda r: float(np.hypot(*(exits[r] - mid))))
            for r, g in near.items():  # the finger nearest the run's middle, and any whose exit lies on it
                if r in out or (r != nearest and g > s.run_tolerance_radii * r_px[r] + s.contact_px):
                    continue
                d = np.hypot(*(run - exits[r]).T)
                own = run[d <= r_px[r]]  # the run's pixels of this finger (a run may hold two)
                out[r] = own if len(own) else run
        return out

    def border_reach_mm(self, ctx: EstimationContext, pixels: Mapping[int, Arr]) -> dict[int, float]:
        """Per finger row, how far past its knuckle, along its strip on the back-of-hand plane, its border contact
        ``pixels[row]`` lie (the median; NaN for the thumb or when they do not meet the plane)."""
        out = {r: float("nan") for r in pixels}
        rows = [r for r in pixels if r > 0]
        if not rows:
            return out
        f = ctx.features
        fx, fy, cx, cy = self._intrinsics(f.image_size[0])
        xy = plane_points(np.concatenate([pixels[r] for r in rows]), f.marker.rotation, f.marker.position_mm,
                          fx, fy, cx, cy)
        start = 0
        for r in rows:
            part = xy[start:start + len(pixels[r])]
            start += len(pixels[r])
            part = part[np.isfinite(part[:, 0])]
            if len(part):
                out[r] = float(np.median(self.sectors.along_across(part, r)[0]))
        return out

    # ------------------------------------------------------------ answers

    def _reach(self, ctx: EstimationContext, row: int, poses: Arr) -> Arr:
        """(n,) finger ``row``'s reach into its own strip for its candidate angles ``poses`` (n, 4)."""
        m = ctx.features.marker
        return self.outline.own_reach([row], poses[None], m.rotation, m.position_mm)[0]

    def _path(self, row: int, start: Arr, end: Arr) -> Arr:
        """(len(_STEPS), 4) poses from ``start`` to ``end`` (flexion joints only), clamped."""
        p = np.repeat(start[None], len(_STEPS), axis=0)
        cols = list(FLEX_COLS)
        p[:, cols] = start[cols] + _STEPS[:, None] * (end[cols] - start[cols])
        return self.limits.clip_ranges(row, p)

    def _reaching(self, ctx: EstimationContext, row: int, pose: Arr, target_mm: float) -> Arr:
        """``pose`` moved toward the outstretched pose just as far as its reach needs to reach ``target_mm``."""
        if row == 0 or not np.isfinite(target_mm):
            return pose
        path = self._path(row, pose, self.outstretched[row])
        ok = np.flatnonzero(self._reach(ctx, row, path) >= target_mm)
        return path[ok[0]] if len(ok) else path[-1]

    def _synergy_move(self, row: int, ref: _Reference, now: Arr, tracked: Sequence[int]) -> Arr | None:
        """(4,) the reference pose moved by the tracked long fingers' weighted mean flexion change; None
        without any."""
        if ref.hand_deg is None or not tracked:
            return None
        w = np.array([1.0 / abs(o - row) for o in tracked])
        delta = (now[list(tracked)] - ref.hand_deg[list(tracked)]) * (w / w.sum())[:, None]
        pred = ref.pose_deg.copy()
        cols = list(FLEX_COLS)
        pred[cols] += self.settings.synergy_share * delta.sum(axis=0)[cols]
        return self.limits.clip_ranges(row, pred)

    def _share(self, reach: Arr, target_mm: float) -> float:
        """The share of a move (its reach ``reach`` at :data:`_STEPS`) that keeps the finger reaching ``target_mm``,
        shrunk to nothing as the whole move falls short by ``off_synergy_short`` of it."""
        if reach[-1] >= target_mm:
            return 1.0
        ok = np.flatnonzero(reach < target_mm)
        cap = float(_STEPS[max(int(ok[0]) - 1, 0)])
        lo, hi = self.settings.off_synergy_short
        short = (target_mm - float(reach[-1])) / max(target_mm, 1e-9)  # how far short, relative to the target
        return cap * min(1.0, max(0.0, (hi - short) / max(hi - lo, 1e-9)))

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        f = ctx.features
        if not fingers or f.marker is None or f.mask_border_px is None or len(f.mask_border_px) == 0:
            self.reset()
            return {}
        prev = ctx.history[-1] if ctx.history else None
        prev_a = np.asarray(prev.angles_deg, dtype=float) if prev is not None and prev.hand_present else None
        abd = np.zeros(5)  # the abductions the straight fingers are tested with: seen (or out of view) ones only
        for r in range(1, 5):
            ref = self._ref[r]
            if ref is not None:
                abd[r] = ref.test_abduction_deg
            elif prev_a is not None and prev is not None and _trusted(prev.fingers.get(FINGERS[r])):
                abd[r] = prev_a[r, MP_ABD]
        found = self.out_of_view(ctx, abd)
        flagged = [r for r in fingers if r in found]
        for r in range(5):
            if r not in flagged:
                self._frames_out[r], self._ref[r] = 0, None
        if not flagged:
            return {}
        s = self.settings
        now = prev_a.copy() if prev_a is not None else None
        if now is not None:
            for r, ans in ctx.answers.items():
                now[r] = ans.angles_deg
        tracked_all = [o for o in range(1, 5) if o not in flagged and (now is not None)]
        border = self.border_reach_mm(ctx, {r: found[r] for r in flagged})
        refs: dict[int, _Reference] = {}
        for r in flagged:
            ref = self._ref[r]
            if ref is None:
                if prev_a is not None:
                    state = prev.fingers.get(FINGERS[r]) if prev is not None else None
                    c0 = float(state.confidence) if state is not None else s.outstretched_confidence
                    base = prev_a[r].copy()
                else:
                    c0, base = s.outstretched_confidence, self.relaxed[r].copy()
                base = self._reaching(ctx, r, base, border[r] * (1.0 - s.reach_slack))
                ref = self._ref[r] = _Reference(base, prev_a, c0, float(abd[r]))
            elif ref.hand_deg is None and prev_a is not None:
                ref.hand_deg = prev_a
            refs[r] = ref
        # each long finger's move toward where the others' motion carries it, its reach checked along it (one batch)
        rows = [r for r in flagged if r > 0 and np.isfinite(border[r])]
        paths = {}
        for r in rows:
            pred = self._synergy_move(r, refs[r], now, tracked_all) \
                if s.synergy_share > 0 and now is not None else None
            paths[r] = self._path(r, refs[r].pose_deg, refs[r].pose_deg if pred is None else pred)
        m = f.marker
        reach: dict[int, Arr] = {}
        if rows:
            got = self.outline.own_reach(rows, np.stack([paths[r] for r in rows]), m.rotation, m.position_mm)
            reach = dict(zip(rows, got, strict=True))
        px_per_mm = self._intrinsics(f.image_size[0])[0] / max(float(m.position_mm[2]), 1.0)
        shares = {r: self._share(reach[r], border[r] * (1.0 - s.reach_slack)) for r in reach
                  if np.any(paths[r][-1] != paths[r][0])}
        shares = held_with_neighbours(shares)
        out: dict[int, FingerAnswer] = {}
        for r in flagged:
            ref = refs[r]
            angles, share, beyond = ref.pose_deg.copy(), 0.0, 0.0
            if r in reach:
                path = paths[r]
                share = shares.get(r, 0.0)
                angles = path[0] + share * (path[-1] - path[0])
                at = float(np.interp(share, _STEPS, reach[r]))  # the reach there (smooth along the move)
                beyond = max(0.0, at * s.reach_model_scale - border[r])
            n = self._frames_out[r] = self._frames_out[r] + 1
            conf = max(s.min_confidence, ref.confidence * s.decay_per_frame ** n)
            out[r] = FingerAnswer(angles, SOURCE, conf, {
                "frames_out_of_view": n, "border_reach_mm": border[r], "synergy_share": share},
                beyond_border=BeyondBorder(beyond, 2.0 * float(self.finger_radius_mm[r]) * beyond, beyond * px_per_mm))
        return out

def held_with_neighbours(shares: Mapping[int, float]) -> dict[int, float]:
    """Per moving out-of-view finger row, the share of the others' move it takes (``shares``), at most that of an
    out-of-view neighbour (row +- 1) that is moving too: a finger held out beyond the border while the others
    curl holds its out-of-view neighbours out with it (index and middle out of the top while ring and little
    curl are one gesture)."""
    out = dict(shares)
    for _ in range(len(out)):
        changed = False
        for r, v in out.items():
            lo = min([out[n] for n in (r - 1, r + 1) if n in out], default=v)
            if lo < v:
                out[r], changed = lo, True
        if not changed:
            break
    return out


def completed_features(features: Features, answers: Mapping[int, FingerAnswer]) -> Features:
    """``features`` with the silhouette grown by the parts of the out-of-view long fingers beyond the border
    (their answers' :class:`~glovedrv.estimation.strategy.BeyondBorder`), so the silhouette
    strategies read a whole hand, not one the frame cuts short. Area: + each finger's part beyond the border;
    hull perimeter: + the lengths of the outermost two (one finger: twice its length); height (and aspect): + the
    longest. The same object when no long finger reaches beyond the border."""
    sil = features.silhouette
    parts = [b for r, a in sorted(answers.items()) if a.source == SOURCE and r > 0
             and (b := a.beyond_border) is not None and b.length_mm > 0.0]
    if sil is None or not parts or not (sil.area_mm2 > 0 and sil.perimeter_mm > 0 and sil.height_px > 0):
        return features
    area = sil.area_mm2 + sum(float(b.area_mm2) for b in parts)
    perim = sil.perimeter_mm + float(parts[0].length_mm) + float(parts[-1].length_mm)
    ka, kp = area / sil.area_mm2, perim / sil.perimeter_mm
    kh = (sil.height_px + HEIGHT_SHARE * max(float(b.height_px) for b in parts)) / sil.height_px
    grown = dataclasses.replace(sil, area_px=sil.area_px * ka, area_norm=sil.area_norm * ka, area_mm2=area,
                                hull_perimeter_px=sil.hull_perimeter_px * kp, perimeter_norm=sil.perimeter_norm * kp,
                                perimeter_mm=perim, height_px=sil.height_px * kh, aspect=sil.aspect * kh)
    return fast_replace(features, silhouette=grown)


@hookimpl
def glovedrv_register_occlusion_strategies(register: Register) -> None:
    """Built-in plugin: ``out_of_view``, with the default :class:`OutOfViewSettings`."""
    register(SOURCE, lambda ctx: OutOfViewStrategy(ctx.hand, ctx.camera))
