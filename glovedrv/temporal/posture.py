"""Beyond the thesis: a prior over whole-hand postures instead of an equal split of the flexion.

The thesis gives every hidden finger the same share of the table's total flexion and then the
grasp synergy's joints (METHOD.md §7, §10-11), so half-open poses (holding a ball) and poses where
neighbouring fingers differ come out wrong. This strategy replaces that last step.

**The prior** (:func:`grasp_library`) is a library of synthetic whole-hand postures drawn from
parametric grasp families, none of them a benchmark keyframe:

- *synergy grasps*: one shared flexion level with correlated per-finger deviations (neighbouring
  fingers move together: the deviations are drawn from a Gaussian whose correlation falls off with
  the distance between fingers), MP from a perturbed S cubic, DIP = k PIP (perturbed);
- *wraps* around a sphere or cylinder of radius 15..60 mm: each finger's total curl is its length
  over the object's radius, shared over MP, PIP and DIP in the ratio a wrap gives (MP least);
- *selective* postures: a random subset of fingers extended, the rest flexed to one level (point,
  scissors, three, ...);
- the thumb: CM palmar uniform, MP from its synergy with noise, IP = k MP, CM radial from eq. 4.8
  with noise, mildly correlated with the fingers' flexion.

**The estimate** for the hidden fingers, per frame (:meth:`PostureStrategy.estimate`): every library
posture is scored (vectorised) by how well it explains what is known,

``score = sum_answered |theta - theta_answer|^2 / sigma_joint^2 * conf
        + (TF - TF_table)^2 / sigma_tf^2            (when the frame's tables give TF)
        + sum_hidden (flex - flex_previous)^2 / sigma_prev^2``

(``flex`` in percent, §7); the best ``top_k`` are re-checked against the current view -- a posture
in which a finger we cannot see would show its tip unoccluded (no other phalanx, own proximal
phalanx or palm in front) is penalised -- and the hidden fingers' joints are the softmax(-score / 2)
weighted mean of the survivors. Source ``posture``; confidence from the weights' spread.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from glovedrv.estimation.strategy import EstimationContext, FingerAnswer
from glovedrv.joints import CM_PALMAR, CM_RADIAL, DIP, MP_ABD, MP_FLEX, PIP, T_IP, T_MP, AnglesDeg
from glovedrv.kinematics import HandGeometry, forward
from glovedrv.profile.models import HandProfile
from glovedrv.synergy import finger_flexion_pct, mp_from_pip, thumb_mp_from_cm, thumb_radial_from_total
from glovedrv.temporal.shadow import View, behind_palm, segment_distances
from glovedrv.temporal.util import Limits

log = logging.getLogger(__name__)

Arr = npt.NDArray[np.float64]
TfLookup = Callable[[EstimationContext], "float | None"]  # four-finger total flexion TF (0..400 pt) or None

LIBRARY_SIZE = 6000
LIBRARY_SEED = 20121


def _finger_corr(rho: float = 0.6) -> Arr:
    d = np.abs(np.subtract.outer(np.arange(4), np.arange(4)))
    return rho ** d


def grasp_library(prof: HandProfile, n: int = LIBRARY_SIZE, seed: int = LIBRARY_SEED) -> AnglesDeg:
    """(n, 5, 4) degrees of synthetic grasp postures (clamped); deterministic for a seed."""
    rng = np.random.default_rng(seed)
    lim = Limits(prof)
    k_dip = prof.synergies.dip_per_pip
    geom = HandGeometry.from_profile(prof)
    chol = np.linalg.cholesky(_finger_corr() + 1e-9 * np.eye(4))
    a = np.zeros((n, 5, 4))
    fam = rng.choice(3, size=n, p=[0.45, 0.35, 0.20])
    # --- synergy grasps
    i = np.flatnonzero(fam == 0)
    level = rng.uniform(0, 100, len(i))[:, None]
    dev = (rng.standard_normal((len(i), 4)) @ chol.T) * rng.uniform(3, 18, (len(i), 1))
    pip = np.clip(level + dev, 0, 100)
    a[i, 1:, PIP] = pip
    a[i, 1:, MP_FLEX] = mp_from_pip(prof, pip) + rng.normal(0, 8, pip.shape)
    a[i, 1:, DIP] = k_dip * pip * rng.uniform(0.7, 1.2, pip.shape)
    # --- wraps around an object of radius R: total curl = length / R, shared MP : PIP : DIP
    i = np.flatnonzero(fam == 1)
    radius = rng.uniform(15, 60, len(i))[:, None]
    length = geom.lengths[1:].sum(axis=1)[None]  # (1, 4)
    curl = np.degrees(length / radius) * rng.uniform(0.8, 1.1, (len(i), 4))
    share = np.array([0.30, 0.42, 0.28]) + rng.normal(0, 0.05, (len(i), 1, 3))
    share = np.clip(share, 0.1, None)
    share = share / share.sum(axis=-1, keepdims=True)
    a[i, 1:, MP_FLEX] = curl * share[..., 0]
    a[i, 1:, PIP] = curl * share[..., 1]
    a[i, 1:, DIP] = curl * share[..., 2]
    # --- selective: some fingers extended, the others flexed to one level
    i = np.flatnonzero(fam == 2)
    ext = rng.random((len(i), 4)) < 0.45
    lvl = rng.uniform(50, 100, (len(i), 1)) + rng.normal(0, 6, (len(i), 4))
    pip = np.where(ext, rng.uniform(0, 15, (len(i), 4)), lvl)
    a[i, 1:, PIP] = pip
    a[i, 1:, MP_FLEX] = mp_from_pip(prof, pip) + rng.normal(0, 6, pip.shape)
    a[i, 1:, DIP] = k_dip * pip * rng.uniform(0.8, 1.15, pip.shape)
    # abduction: small, wider when extended
    ext_amount = 1.0 - np.clip(a[:, 1:, PIP] / 100.0, 0, 1)
    a[:, 1:, MP_ABD] = rng.normal(0, 4, (n, 4)) * ext_amount * np.array([1.0, 0.3, 0.8, 1.5])
    # --- thumb, mildly correlated with the fingers' mean flexion
    mean_flex = np.clip(a[:, 1:, PIP].mean(axis=1) / 100.0, 0, 1)
    cm = np.clip(rng.uniform(0, 90, n) * 0.7 + 27 * mean_flex, 0, 90)
    mp = thumb_mp_from_cm(prof, cm) + rng.normal(0, 8, n)
    a[:, 0, CM_PALMAR] = cm
    a[:, 0, T_MP] = mp
    a[:, 0, T_IP] = prof.synergies.ip_per_mp * mp * rng.uniform(0.7, 1.2, n)
    total = a[:, 0, CM_PALMAR] + a[:, 0, T_MP] + a[:, 0, T_IP]
    a[:, 0, CM_RADIAL] = thumb_radial_from_total(prof, total) + rng.normal(0, 6, n)
    return lim.clamp(a)


class PostureStrategy:
    """Hidden fingers from a posture prior scored against the answered fingers, the table TF and the past."""

    name = "posture"

    def __init__(self, prof: HandProfile, geom: HandGeometry | None = None, *, library: AnglesDeg | None = None,
                 tf_lookup: TfLookup | None = None, sigma_joint_deg: float = 8.0, sigma_tf_pt: float = 30.0,
                 sigma_prev_pct: float = 12.0, top_k: int = 48) -> None:
        self.prof = prof
        self.geom = geom or HandGeometry.from_profile(prof)
        self.limits = Limits(prof)
        self.library = grasp_library(prof) if library is None else np.asarray(library, dtype=float)
        self.flex = finger_flexion_pct(self.library, prof)  # (N, 4)
        self.thumb_flex = self.library[:, 0, [CM_PALMAR, T_MP, T_IP]].sum(axis=1) / 2.3  # percent of 230 deg
        self.tf = self.flex.sum(axis=1)
        self.tf_lookup = tf_lookup or default_tf_lookup
        self.sig_j, self.sig_tf, self.sig_prev = sigma_joint_deg, sigma_tf_pt, sigma_prev_pct
        self.top_k = int(top_k)

    def reset(self) -> None:
        pass

    def _flex_of(self, angles: AnglesDeg) -> Arr:
        """(5,) flexion percent of a (5, 4) pose: thumb (of 230 deg) then the four fingers."""
        a = np.asarray(angles, dtype=float)
        return np.concatenate([[a[0, [CM_PALMAR, T_MP, T_IP]].sum() / 2.3], finger_flexion_pct(a, self.prof)])

    def scores(self, answers: dict[int, Arr], confidences: dict[int, float], hidden: Sequence[int],
               tf_obs: float | None, previous: AnglesDeg | None) -> Arr:
        """(N,) score of every library posture (lower is better)."""
        s = np.zeros(self.library.shape[0])
        for r, ang in answers.items():
            d = (self.library[:, r] - ang) / self.sig_j
            s += confidences.get(r, 1.0) * np.sum(d * d, axis=1)
        if tf_obs is not None and np.isfinite(tf_obs):
            s += ((self.tf - tf_obs) / self.sig_tf) ** 2
        if previous is not None:
            pf = self._flex_of(previous)
            lib = np.column_stack([self.thumb_flex, self.flex])
            for r in hidden:
                s += ((lib[:, r] - pf[r]) / self.sig_prev) ** 2
        return s

    def hidden_consistency(self, cand: AnglesDeg, hidden: Sequence[int], ctx: EstimationContext) -> Arr:
        """(k,) number of hidden fingers whose tip would be in plain view in each candidate posture
        (no other finger's phalanx, own proximal phalanx or palm in front of it), vectorised."""
        m = ctx.features.marker
        if m is None or not hidden:
            return np.zeros(cand.shape[0])
        rot, pos = np.asarray(m.rotation, dtype=float), np.asarray(m.position_mm, dtype=float)
        joints = forward(cand, self.geom) @ rot.T + pos  # (k, 5, 4, 3)
        view = View(cand[0], rot, pos)
        bad = np.zeros(cand.shape[0])
        for r in hidden:
            tips = joints[:, r, 3]
            rows = [q for q in range(5) if q != r]
            a = np.concatenate([joints[:, rows, :3].reshape(len(cand), -1, 3), joints[:, r, None, 0]], axis=1)
            b = np.concatenate([joints[:, rows, 1:].reshape(len(cand), -1, 3), joints[:, r, None, 1]], axis=1)
            rad = np.concatenate([self.geom.radii[rows].reshape(-1), self.geom.radii[r, :1]])
            d, s = segment_distances(tips, a, b)
            hid = np.any((d < rad) & (s < 1.0 - 1e-9), axis=1) | behind_palm(tips, view, self.prof)
            bad += ~hid
        return bad

    def estimate(self, ctx: EstimationContext, fingers: Sequence[int]) -> dict[int, FingerAnswer]:
        hidden = [r for r in fingers if r not in ctx.answers]
        if not hidden:
            return {}
        answers = {r: np.asarray(a.angles_deg, dtype=float) for r, a in ctx.answers.items()}
        confs = {r: float(np.clip(a.confidence, 0.05, 1.0)) for r, a in ctx.answers.items()}
        prev = None
        if ctx.history and ctx.history[-1].hand_present:
            prev = np.asarray(ctx.history[-1].angles_deg, dtype=float)
        tf_obs = self.tf_lookup(ctx)
        s = self.scores(answers, confs, hidden, tf_obs, prev)
        k = min(self.top_k, s.shape[0])
        idx = np.argpartition(s, k - 1)[:k]
        s_k = s[idx] + 4.0 * self.hidden_consistency(self.library[idx], hidden, ctx)
        w = np.exp(-0.5 * (s_k - s_k.min()))
        w /= w.sum()
        est = np.tensordot(w, self.library[idx], axes=1)  # (5, 4)
        eff = 1.0 / float(np.sum(w * w))  # effective number of postures
        conf = float(np.clip(0.75 - 0.01 * eff, 0.3, 0.75))
        return {r: FingerAnswer(self.limits.clamp_finger(r, est[r]), self.name, conf,
                                {"tf_obs": tf_obs, "effective_postures": eff}) for r in hidden}


def default_tf_lookup(ctx: EstimationContext) -> float | None:
    """TF (eq. 3.1 / 3.4) from the frame's table set at the thumb total angle of ``ctx.answers[0]``
    (or the middle of the keys when the thumb is not answered yet); None without tables or silhouette."""
    tables = ctx.tables
    sil = ctx.features.silhouette
    stack = getattr(tables, "total_flexion", None) if tables is not None else None
    if stack is None or sil is None:
        return None
    try:
        area, perim = tables.feature_axes(sil)
        thumb = ctx.answers.get(0)
        key = (float(np.sum(np.asarray(thumb.angles_deg)[[CM_PALMAR, T_MP, T_IP]])) if thumb is not None
               else float(np.median(stack.keys)))
        tf, _ = stack.lookup1(area, perim, key)
        return float(tf)
    except Exception:  # noqa: BLE001 - an optional refinement: never break the frame
        log.debug("table TF lookup failed", exc_info=True)
        return None
