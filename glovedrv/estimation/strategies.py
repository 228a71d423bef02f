"""The built-in occlusion strategies: ``ik``, ``table``, ``aspect_table``, ``hold``.

- ``ik`` (§4): visible tips -> joints (long fingers: :mod:`glovedrv.ik.fingers`;
  thumb: :mod:`glovedrv.ik.thumb`).
- ``aspect_table`` (§9): hidden thumb -> aspect ratio -> T (aspect tables, eq. 3.1
  + linear between aspect tables) -> thumb joints (eq. 4.7, 4.6, 2.3, 4.8).
- ``table`` (§7-8): hidden long fingers -> TF from (A, P) and T (eq. 3.1, 3.4),
  minus the flexion of the fingers already answered, split equally; PIP from TF_i
  (``pip_from_tf``: ``synergy`` inverts the finger's flexion along the synergies,
  ``thesis`` reads TF_i percent as PIP degrees, eq. 3.2), DIP eq. 2.2, MP eq. 3.3,
  abduction 0 (not estimated).
- ``hold``: the previous estimate's angles, confidence decaying per frame; a
  relaxed pose before any estimate.

Each is built by a factory ``factory(ComponentContext)`` (registered by the hookimpl
at the end of this module); the ``estimation`` setting may carry the
options named in docs/estimation.md.
"""

from __future__ import annotations

import bisect
import logging
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer, wrist_of
from glovedrv.estimation.tables import TableStack
from glovedrv.hookspecs import Register, hookimpl
from glovedrv.ik import fingers as ikm
from glovedrv.ik.thumb import ThumbModel
from glovedrv.joints import CM_PALMAR, DIP, FINGERS, MP_FLEX, PIP, T_IP, T_MP
from glovedrv.kinematics import HandGeometry
from glovedrv.limits import JointLimits, limit_arrays
from glovedrv.profile.models import HandProfile
from glovedrv.settings import Settings
from glovedrv.synergy import ThumbSynergy, dip_ratios, grasp_pose, thumb_from_total

log = logging.getLogger(__name__)

DEFAULT_THUMB_TOTAL_DEG = 100.0  # T when nothing tells it (no thumb answer, no history): a relaxed thumb
IK_MISS_CONF_MM = 10.0  # confidence of a tip beyond the model's reach falls as exp(-miss / this)
IK_REJECT_MM = 40.0  # a ray this far from every reachable tip is a false marker: leave the finger to others
HOLD_DECAY = 0.85  # per held frame
CCD_MAX_ITER = 100  # CCD converges slowly near the goal (tools/bench_ik.py); the closed form needs none


def _opt(settings: Settings | Mapping[str, Any], key: str, default: Any) -> Any:
    """Option ``key`` of the ``estimation`` setting (``settings`` may also be that mapping itself)."""
    est = settings.estimation if isinstance(settings, Settings) else settings.get("estimation", settings)
    return est.get(key, default) if isinstance(est, Mapping) else default


class IKStrategy:
    """Visible fingertips -> joints by inverse kinematics (§4)."""

    name = "ik"

    def __init__(self, hand: HandProfile, settings: Settings | Mapping[str, Any] | None = None) -> None:
        settings = settings or {}
        self.solver = str(_opt(settings, "ik_solver", "analytic"))
        if self.solver not in ("analytic", "ccd"):
            raise ValueError(f"ik_solver must be 'analytic' or 'ccd', got {self.solver!r}")
        self.geom = HandGeometry.from_profile(hand)
        self.model = ikm.FingerModel.from_profile(hand, self.geom)
        self.rays = ikm.RayCaster(self.geom)
        self.thumb = ThumbModel(hand, self.geom, radial=str(_opt(settings, "thumb_radial", "solved")))

    def reset(self) -> None:
        pass

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        f = ctx.features
        m = f.marker
        out: dict[int, FingerAnswer] = {}
        if m is None:
            return out
        tips = f.tips_px
        tl = tips.tolist()
        want = [i for i in fingers if math.isfinite(tl[i][0]) and math.isfinite(tl[i][1])]
        longs_l = [i for i in want if i > 0]
        prev = ctx.history[-1].angles_deg if ctx.history else None
        if longs_l:
            longs = np.array(longs_l, dtype=np.intp)
            idx = longs - 1
            o, d = self.rays.rays(tips[longs], ctx.camera, m.rotation, m.position_mm, longs_l)
            goal = ikm.select_goal(self.model, idx, o, d, prev[longs] if prev is not None else None)
            if self.solver == "ccd":
                init = prev[longs] if prev is not None else None
                ang, err, _ = ikm.solve_ccd(self.model, idx, goal.point, init, max_iter=CCD_MAX_ITER)
                err = err.tolist()
            else:
                sols = [ikm.solve_analytic1(self.model, i - 1, g[0], g[1], g[2])
                        for i, g in zip(longs_l, goal.point.tolist(), strict=True)]
                ang = [np.array(a_n) for a_n, _ in sols]
                err = [e_n for _, e_n in sols]
            miss = goal.miss_mm.tolist()
            hits = goal.hit.tolist()
            for n, i in enumerate(longs_l):
                if miss[n] > IK_REJECT_MM:
                    continue
                conf = math.exp(-(miss[n] + float(err[n])) / IK_MISS_CONF_MM)
                out[i] = FingerAnswer(ang[n], "ik", conf, {"goal_base_mm": goal.point[n], "hit": hits[n]})
        if 0 in want:
            r = self.thumb.solve_pixel(tips[0], m.rotation, m.position_mm, ctx.camera,
                                       solver="ccd" if self.solver == "ccd" else "newton")
            conf_t = math.exp(-r.residual_px / 5.0) * math.exp(-r.tip_error_mm / IK_MISS_CONF_MM)
            out[0] = FingerAnswer(r.angles_deg, "ik", conf_t, {"goal_base_mm": r.goal_base,
                                                                "residual_px": r.residual_px})
        return out


class AspectTableStrategy:
    """Hidden thumb -> T from the aspect tables -> thumb joints (§9)."""

    name = "aspect_table"

    def __init__(self, hand: HandProfile, settings: Settings | Mapping[str, Any] | None = None) -> None:
        self.syn = ThumbSynergy.from_profile(hand)

    def reset(self) -> None:
        pass

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        ts, sil = ctx.tables, ctx.features.silhouette
        if 0 not in fingers or ts is None or ts.thumb_total is None or sil is None or not math.isfinite(sil.aspect):
            return {}
        a, p = ts.feature_axes(sil)
        if a <= 0:
            return {}
        total, conf = ts.thumb_total.lookup1(a, p, float(sil.aspect), *_tilt_keys(ctx, ts.thumb_total))
        ang = thumb_from_total(self.syn, total)
        return {0: FingerAnswer(ang, "aspect_table", float(conf), thumb_total_deg=total)}


class TableStrategy:
    """Hidden long fingers -> total flexion from the (A, P) tables at the thumb's T (§7-8)."""

    name = "table"

    def __init__(self, hand: HandProfile, settings: Settings | Mapping[str, Any] | None = None) -> None:
        settings = settings or {}
        self.mode = str(_opt(settings, "pip_from_tf", "synergy"))
        if self.mode not in ("synergy", "thesis"):
            raise ValueError(f"pip_from_tf must be 'synergy' or 'thesis', got {self.mode!r}")
        lo, hi = limit_arrays(hand)
        self.full = (hi[1:, DIP] + hi[1:, PIP] + hi[1:, MP_FLEX]).tolist()  # 100 % flexion per finger, deg
        self.k = float(hand.synergies.dip_per_pip)
        self.limits = JointLimits.from_profile(hand)
        self.hand = hand
        self.mp_cubic = tuple(hand.synergies.mp_from_pip)
        self.mp_lo, self.mp_hi = (float(x) for x in hand.limits_deg.index.mp_flex)  # as synergy.mp_from_pip
        # flexion % along the synergy as a function of PIP (monotone), per finger, for the inverse
        pip = np.linspace(lo[1:, PIP].min(), hi[1:, PIP].max(), 401)
        a = grasp_pose(hand, np.repeat(pip[:, None], 4, axis=1), 0.0)
        flex = (a[:, 1:, DIP] + a[:, 1:, PIP] + a[:, 1:, MP_FLEX]) / np.asarray(self.full) * 100.0
        self._inv = [(np.maximum.accumulate(flex[:, j]).tolist(), a[:, 1 + j, PIP].tolist()) for j in range(4)]
        # fingers whose PIP-from-TF_i answer is the same function (same inverse and PIP limits; pip_for)
        # per-finger couplings (the profile's ``coupling``; None = the shared synergies above)
        self.k_f = dip_ratios(hand).tolist()
        self.mp_lin = [None if (c := getattr(hand.coupling, f)) is None
                       else (c.mp_from_pip, *(float(x) for x in getattr(hand.limits_deg, f).mp_flex))
                       for f in FINGERS[1:]]
        keys = [(tuple(self._inv[j][0]), tuple(self._inv[j][1]), float(lo[1 + j, PIP]), float(hi[1 + j, PIP]),
                 self.k_f[j], self.mp_lin[j]) for j in range(4)]
        self._group = [keys.index(k) for k in keys]

    def reset(self) -> None:
        pass

    def pip_for(self, finger: int, tf_pct: float) -> float:
        """PIP (deg) of long finger ``finger`` (1..4) for flexion ``tf_pct`` (0..100 %)."""
        if self.mode == "thesis":
            return self.limits.clip_joint1(finger, PIP, tf_pct)  # eq. 3.2
        xs, ys = self._inv[finger - 1]
        if tf_pct <= xs[0]:
            return ys[0]
        if tf_pct >= xs[-1]:
            return ys[-1]
        j = bisect.bisect_left(xs, tf_pct)
        x0, x1 = xs[j - 1], xs[j]
        return ys[j - 1] + (ys[j] - ys[j - 1]) * ((tf_pct - x0) / (x1 - x0) if x1 > x0 else 0.0)

    def thumb_total(self, ctx: EstimationContext) -> float:
        a = ctx.answers.get(0)
        if a is not None:
            return float(a.angles_deg[CM_PALMAR] + a.angles_deg[T_MP] + a.angles_deg[T_IP])
        if ctx.history:
            h = ctx.history[-1].angles_deg
            return float(h[0, CM_PALMAR] + h[0, T_MP] + h[0, T_IP])
        return DEFAULT_THUMB_TOTAL_DEG

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        ts, sil = ctx.tables, ctx.features.silhouette
        hidden = [i for i in fingers if i > 0 and i not in ctx.answers]
        if not hidden or ts is None or ts.total_flexion is None or sil is None:
            return {}
        a, p = ts.feature_axes(sil)
        if a <= 0:
            return {}
        tf, conf = ts.total_flexion.lookup1(a, p, self.thumb_total(ctx), *_tilt_keys(ctx, ts.total_flexion))
        known = 0.0
        for i, ans in ctx.answers.items():
            if i > 0:
                v = ans.angles_deg
                known += (float(v[DIP]) + float(v[PIP]) + float(v[MP_FLEX])) / self.full[i - 1] * 100.0
        rest = (tf - known) / len(hidden)
        if rest < 0.0 or rest > 100.0:  # the visible fingers explain more (or less) than the table allows
            conf *= math.exp(-abs(rest - min(max(rest, 0.0), 100.0)) / 25.0)
        rest = min(max(rest, 0.0), 100.0)
        out = {}
        a3, b3, c3 = self.mp_cubic
        conf = float(conf)
        done: dict[int, list[float]] = {}  # fingers with the same inverse (the same limits) share the joints
        for i in hidden:
            g = self._group[i - 1]
            row = done.get(g)
            if row is None:
                pip = self.pip_for(i, rest)
                lin = self.mp_lin[i - 1]
                if lin is None:
                    mp = min(max(((a3 * pip + b3) * pip + c3) * pip, self.mp_lo), self.mp_hi)  # eq. 3.3 (mp_from_pip)
                else:  # the finger's own coupling (synergy.mp_from_pip_fingers)
                    mp = min(max(lin[0] * pip, lin[1]), lin[2])
                row = done[g] = [mp, 0.0, pip, self.k_f[i - 1] * pip]
            out[i] = FingerAnswer(np.array(row), "table", conf, {"finger_flexion_pct": rest}, total_flexion_pt=tf)
        return out


class HoldStrategy:
    """The previous estimate's angles (confidence decays); a relaxed pose before any estimate."""

    name = "hold"

    def __init__(self, hand: HandProfile, settings: Settings | Mapping[str, Any] | None = None) -> None:
        self.rest = grasp_pose(hand, 15.0, 20.0)

    def reset(self) -> None:
        pass

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        if ctx.history:
            last = ctx.history[-1]
            return {i: FingerAnswer(last.angles_deg[i].copy(), "hold", _conf_of(last, i) * HOLD_DECAY)
                    for i in fingers}
        return {i: FingerAnswer(self.rest[i].copy(), "hold", 0.0) for i in fingers}


def _tilt_keys(ctx: EstimationContext, stack: TableStack) -> list[float]:
    """The frame's values of the stack's extra key axes (pitch_deg / roll_deg)."""
    if len(stack.key_axes) == 1:
        return []
    w = wrist_of(ctx)
    roll, pitch = (w.rotation_deg[0], w.rotation_deg[1]) if w is not None else (0.0, 0.0)
    return [pitch if ax == "pitch_deg" else roll for ax in stack.key_axes[1:]]


def _conf_of(est: Any, i: int) -> float:
    from glovedrv.joints import FINGERS

    st = est.fingers.get(FINGERS[i]) if isinstance(est.fingers, Mapping) else None
    return float(st.confidence) if st is not None else 0.0


@hookimpl
def glovedrv_register_occlusion_strategies(register: Register) -> None:
    """Built-in plugin: ``ik``, ``aspect_table``, ``table`` and ``hold``, each ``cls(ctx.hand, ctx.settings)``."""
    for cls in (IKStrategy, AspectTableStrategy, TableStrategy, HoldStrategy):
        register(cls.name, lambda ctx, _cls=cls: _cls(ctx.hand, ctx.settings))
