"""Keyframed motions: YAML files of timed poses, interpolated smoothly (docs/renderer.md).

```yaml
name: open_to_fist
description: all fingers close into a fist and open again
fps: 30                       # frames per second when played (default 30)
interpolation: smooth         # smooth (default) | ease | linear
wrist: {position_mm: [0, 0, 350], rotation_deg: [0, 0, 0]}   # default for every keyframe
keyframes:
  - t: 0.0                    # seconds, strictly increasing
    grasp: {pip: 0, thumb_cm: 10}          # shorthand on the grasp synergies (synergy.grasp_pose)
  - t: 1.5
    grasp: {pip: 100, thumb_cm: 80}
    angles_deg: {index: {mp_abd: 0}}       # partial angles override the grasp / carry over
    wrist: {rotation_deg: [0, 20, 0]}      # partial wrists carry over too
```
A joint a keyframe does not give keeps its value from the previous keyframe
(from the first keyframe: 0, except ``dip`` / ``ip`` which stay "from the
synergies" = NaN until some keyframe gives them). ``smooth`` is a monotone
cubic Hermite spline (PCHIP slopes, zero slope at the first and last keyframe):
C1, passes through every keyframe, never overshoots them. ``ease`` is a
smoothstep from keyframe to keyframe (velocity 0 at each); ``linear`` is linear.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from glovedrv.errors import ProfileError, short_repr
from glovedrv.joints import DIP, T_IP
from glovedrv.pose import Pose, WristPose, angles_from_dict, finite_number
from glovedrv.profile.models import HandProfile

F64 = npt.NDArray[np.float64]

INTERPOLATIONS = ("smooth", "ease", "linear")
_TOP_KEYS = {"name", "description", "fps", "interpolation", "hand", "wrist", "keyframes", "loop"}
_KEY_KEYS = {"t", "angles_deg", "grasp", "wrist"}
_GRASP_KEYS = {"pip", "thumb_cm", "abd"}
MAX_FPS = 1000.0
MAX_KEYFRAMES = 10000


def builtin_motions_dir() -> Path:
    from glovedrv.profile.io import builtin_profiles_dir

    return builtin_profiles_dir() / "motions"


LEAVES_VIEW = ("hand_away",)  # built-in motions in which the hand leaves the camera's view on purpose
SETUP_MOTIONS = ("calibration",)  # built-in motions made for `glovedrv setup`, not for benchmarks


def list_motions(*, in_view: bool = False) -> list[str]:
    """The built-in motions (``glovedrv/data/profiles/motions``) and the user's (``$GLOVEDRV_HOME/motions``).

    ``in_view``: leave out :data:`LEAVES_VIEW` (for front-end benchmarks, where a hand out of view is a miss)
    and :data:`SETUP_MOTIONS` (setup's calibration capture).
    """
    from glovedrv.profile.io import user_store_dir

    names = {p.stem for d in (builtin_motions_dir(), user_store_dir() / "motions") if d.is_dir()
             for p in d.glob("*.yaml")}
    return sorted(names - set(LEAVES_VIEW) - set(SETUP_MOTIONS) if in_view else names)


def resolve_motion(name_or_path: str | os.PathLike[str]) -> Path:
    """A motion name (user store ``motions/``, then the built-ins) or a path -> an existing file."""
    from glovedrv.profile.io import resolve_file, user_store_dir

    def check(s: str) -> None:
        if not s or not all(c.isalnum() or c in "_-." for c in s):
            raise ProfileError("not a motion name (letters, digits, _ - .) or a .yaml path", path=s or "''")

    return resolve_file(name_or_path, [(user_store_dir() / "motions", None), (builtin_motions_dir(), None)],
                        check=check, missing="motion file not found", exists=Path.is_file,
                        unknown=lambda s: f"no motion named {s!r} (built-ins: {', '.join(list_motions()) or 'none'})")


@dataclass(frozen=True)
class Motion:
    """A keyframed motion. Arrays: ``times_s`` (K,), ``angles_deg`` (K, 5, 4) (NaN = synergy),
    ``position_mm`` (K, 3) and ``rotation_deg`` (K, 3) of the wrist."""

    name: str
    fps: float
    times_s: F64
    angles_deg: F64
    position_mm: F64
    rotation_deg: F64
    interpolation: str = "smooth"
    hand: str = "right"
    description: str = ""
    loop: bool = False  # the file's hint that it is made to loop (last keyframe = first)
    path: str = ""
    synergy_ratios: tuple[float | F64, float] = (2.0 / 3.0, 4.0 / 3.0)  # DIP/PIP (or per long finger, (4,)), IP/MP

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1])

    @property
    def frame_count(self) -> int:
        """Frames of one pass at ``fps``: t = 0, 1/fps, ... <= duration."""
        return int(np.floor(self.duration_s * self.fps + 1e-9)) + 1

    def pose_at(self, t_s: float) -> Pose:
        """The pose at time ``t_s`` (clamped to [0, duration])."""
        a, p, r = self.sample(np.array([float(t_s)]))
        return Pose(a[0], WristPose(tuple(p[0].tolist()), tuple(r[0].tolist())), self.hand)  # type: ignore[arg-type]

    def sample(self, t_s: npt.ArrayLike) -> tuple[F64, F64, F64]:
        """Vectorised: times (N,) -> angles (N, 5, 4), wrist positions (N, 3), rotations (N, 3)."""
        t = np.clip(np.asarray(t_s, dtype=float).reshape(-1), 0.0, self.duration_s)
        k = self.times_s.shape[0]
        if k == 1:
            n = t.shape[0]
            return (np.repeat(self.angles_deg, n, 0), np.repeat(self.position_mm, n, 0),
                    np.repeat(self.rotation_deg, n, 0))
        filled = self.angles_deg.copy()
        rd, ri = self.synergy_ratios
        filled[:, 1:, DIP] = np.where(np.isnan(filled[:, 1:, DIP]), rd * filled[:, 1:, 2], filled[:, 1:, DIP])
        filled[:, 0, T_IP] = np.where(np.isnan(filled[:, 0, T_IP]), ri * filled[:, 0, 2], filled[:, 0, T_IP])
        vals = np.concatenate([filled.reshape(k, 20), self.position_mm, self.rotation_deg], axis=1)
        nan = np.concatenate([np.isnan(self.angles_deg).reshape(k, 20), np.zeros((k, 6), bool)], axis=1)
        out = _interpolate(self.times_s, vals, nan, t, self.interpolation)
        return out[:, :20].reshape(-1, 5, 4), out[:, 20:23], out[:, 23:26]

    def frame_times(self, loops: int = 1) -> Iterator[float]:
        """Times of ``loops`` passes at ``fps`` (a looping pass omits its last frame, which equals the first)."""
        n = self.frame_count
        for i in range(loops * n):
            yield (i % n) / self.fps


def _pchip_slopes(t: F64, y: F64) -> F64:
    """Fritsch-Carlson slopes (K, D) with zero slope at both ends."""
    h = np.diff(t)[:, None]
    d = np.diff(y, axis=0) / h
    m = np.zeros_like(y)
    if len(t) > 2:
        d0, d1 = d[:-1], d[1:]
        w1 = 2 * h[1:] + h[:-1]
        w2 = h[1:] + 2 * h[:-1]
        same = (d0 * d1) > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            hm = (w1 + w2) / (w1 / d0 + w2 / d1)
        m[1:-1] = np.where(same, hm, 0.0)
    return m


def _interpolate(t: F64, y: F64, nan: npt.NDArray[np.bool_], tq: F64, kind: str) -> F64:
    """Interpolate columns of ``y`` (K, D) at ``tq``; where ``nan`` (K, D) marks both ends of a span, NaN."""
    i = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 2)
    t0, t1 = t[i], t[i + 1]
    s = ((tq - t0) / (t1 - t0))[:, None]
    y0, y1 = y[i], y[i + 1]
    if kind == "linear":
        out = y0 + (y1 - y0) * s
    elif kind == "ease":
        out = y0 + (y1 - y0) * (s * s * (3 - 2 * s))
    else:
        m = _pchip_slopes(t, y)
        h = (t1 - t0)[:, None]
        s2, s3 = s * s, s * s * s
        h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
        out = h00 * y0 + h10 * h * m[i] + h01 * y1 + h11 * h * m[i + 1]
    return np.where(nan[i] & nan[i + 1], np.nan, out)


# ---------------------------------------------------------------- loading

def _number(v: Any, path: str, key: str, *, positive: bool = False) -> float:
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not finite_number(v):
        raise ProfileError(f"must be a finite number (got {short_repr(v)})", path=path, key=key)
    if positive and v <= 0:
        raise ProfileError(f"must be > 0 (got {v!r})", path=path, key=key)
    return float(v)


def _vec3(v: Any, path: str, key: str) -> tuple[float, float, float]:
    if not isinstance(v, (list, tuple)) or len(v) != 3:
        raise ProfileError("must be a list of three numbers", path=path, key=key)
    x, y, z = (_number(e, path, key) for e in v)
    return (x, y, z)


def _partial_wrist(data: Any, path: str, key: str) -> dict[str, tuple[float, float, float]]:
    if not isinstance(data, dict):
        raise ProfileError("must be a mapping with position_mm and/or rotation_deg", path=path, key=key)
    out: dict[str, tuple[float, float, float]] = {}
    for k, v in data.items():
        if k not in ("position_mm", "rotation_deg"):
            raise ProfileError("unknown key (expected position_mm, rotation_deg)", path=path, key=f"{key}.{k}")
        out[k] = _vec3(v, path, f"{key}.{k}")
    if "position_mm" in out and out["position_mm"][2] <= 0:
        raise ProfileError("z must be > 0 (the hand must be in front of the camera)", path=path,
                           key=f"{key}.position_mm")
    return out


def _grasp(data: Any, prof: HandProfile, path: str, key: str) -> F64:
    from glovedrv.synergy import grasp_pose

    if not isinstance(data, dict):
        raise ProfileError("must be a mapping {pip: deg or [4 x deg], thumb_cm: deg, abd: deg}", path=path, key=key)
    for k in data:
        if k not in _GRASP_KEYS:
            raise ProfileError("unknown key (expected pip, thumb_cm, abd)", path=path, key=f"{key}.{k}")
    if "pip" not in data:
        raise ProfileError("required key is missing", path=path, key=f"{key}.pip")
    pip_v = data["pip"]
    if isinstance(pip_v, list):
        if len(pip_v) != 4:
            raise ProfileError("must be one number or a list of 4 (index, middle, ring, little)", path=path,
                               key=f"{key}.pip")
        pip = np.array([_number(v, path, f"{key}.pip[{j}]") for j, v in enumerate(pip_v)])
    else:
        pip = np.array(_number(pip_v, path, f"{key}.pip"))
    cm = _number(data.get("thumb_cm", 0.0), path, f"{key}.thumb_cm")
    abd = _number(data.get("abd", 0.0), path, f"{key}.abd")
    return np.asarray(grasp_pose(prof, pip, cm, abd), dtype=float).reshape(5, 4)


def motion_from_dict(data: Any, path: str = "<motion>", hand: HandProfile | None = None) -> Motion:
    """Validate a parsed motion file; every error is a ProfileError naming ``path`` and the key."""
    if not isinstance(data, dict):
        raise ProfileError("a motion must be a mapping with name, keyframes (and optionally fps, ...)", path=path)
    for k in data:
        if k not in _TOP_KEYS:
            raise ProfileError(f"unknown key (expected {', '.join(sorted(_TOP_KEYS))})", path=path, key=str(k))
    name = data.get("name", Path(path).stem)
    if not isinstance(name, str) or not name:
        raise ProfileError("must be a non-empty string", path=path, key="name")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise ProfileError("must be a string", path=path, key="description")
    fps = _number(data.get("fps", 30.0), path, "fps", positive=True)
    if fps > MAX_FPS:
        raise ProfileError(f"must be <= {MAX_FPS:g} (got {fps:g})", path=path, key="fps")
    interp = data.get("interpolation", "smooth")
    if interp not in INTERPOLATIONS:
        raise ProfileError(f"must be one of {', '.join(INTERPOLATIONS)} (got {interp!r})", path=path,
                           key="interpolation")
    loop = data.get("loop", False)
    if not isinstance(loop, bool):
        raise ProfileError(f"must be true or false (got {loop!r})", path=path, key="loop")
    side = data.get("hand", hand.hand if hand is not None else "right")
    if side not in ("right", "left"):
        raise ProfileError(f"must be 'right' or 'left' (got {side!r})", path=path, key="hand")
    wrist = {"position_mm": (0.0, 0.0, 350.0), "rotation_deg": (0.0, 0.0, 0.0)}
    if "wrist" in data:
        wrist.update(_partial_wrist(data["wrist"], path, "wrist"))
    keys = data.get("keyframes")
    if not isinstance(keys, list) or not keys:
        raise ProfileError("must be a non-empty list of keyframes", path=path, key="keyframes")
    if len(keys) > MAX_KEYFRAMES:
        raise ProfileError(f"at most {MAX_KEYFRAMES} keyframes", path=path, key="keyframes")
    prof = hand
    cur = np.zeros((5, 4))
    cur[1:, DIP] = np.nan
    cur[0, T_IP] = np.nan
    times, angles, pos, rot = [], [], [], []
    for j, kf in enumerate(keys):
        kk = f"keyframes[{j}]"
        if not isinstance(kf, dict):
            raise ProfileError("must be a mapping with t and angles_deg / grasp / wrist", path=path, key=kk)
        for k in kf:
            if k not in _KEY_KEYS:
                raise ProfileError(f"unknown key (expected {', '.join(sorted(_KEY_KEYS))})", path=path,
                                   key=f"{kk}.{k}")
        if "t" not in kf:
            raise ProfileError("required key is missing", path=path, key=f"{kk}.t")
        t = _number(kf["t"], path, f"{kk}.t")
        if t < 0:
            raise ProfileError(f"must be >= 0 (got {t:g})", path=path, key=f"{kk}.t")
        if times and t <= times[-1]:
            raise ProfileError(f"must be later than the previous keyframe's t = {times[-1]:g}", path=path,
                               key=f"{kk}.t")
        if "grasp" in kf:
            if prof is None:
                from glovedrv.profile.io import load_hand_profile

                prof = load_hand_profile(f"default_{side}")
            cur = _grasp(kf["grasp"], prof, path, f"{kk}.grasp")
            cur[1:, DIP] = np.nan  # = the synergy, so later keyframes' PIP / MP carry it along
            cur[0, T_IP] = np.nan
        if "angles_deg" in kf:
            given = angles_from_dict(kf["angles_deg"], path, f"{kk}.angles_deg")
            cur = np.where(np.isnan(given), cur, given)
        if "wrist" in kf:
            wrist = {**wrist, **_partial_wrist(kf["wrist"], path, f"{kk}.wrist")}
        times.append(t)
        angles.append(cur.copy())
        pos.append(wrist["position_mm"])
        rot.append(wrist["rotation_deg"])
    ratios: tuple[float | F64, float] = (2.0 / 3.0, 4.0 / 3.0)
    if prof is not None:
        from glovedrv.synergy import dip_ratios

        ratios = (dip_ratios(prof), prof.synergies.ip_per_mp)
    return Motion(name, fps, np.array(times), np.array(angles), np.array(pos, dtype=float),
                  np.array(rot, dtype=float), interp, side, desc, loop, path, ratios)


def load_motion(name_or_path: str | os.PathLike[str], hand: HandProfile | None = None) -> Motion:
    """Load a motion by name (built-in ``glovedrv/data/profiles/motions/NAME.yaml``, user store first) or path.

    ``hand`` supplies the synergies for ``grasp:`` keyframes (default: the built-in
    default profile of the motion's hand side).
    """
    from glovedrv.profile.io import read_yaml

    p = resolve_motion(name_or_path)
    return motion_from_dict(read_yaml(p), str(p), hand)
