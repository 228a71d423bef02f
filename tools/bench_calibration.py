"""A hand with its own proportions, before and after `glovedrv setup`: hidden-joint MAE at held poses.

    python tools/bench_calibration.py [--seeds report|dev|301,302] [--size 1.1] [--table-poses 20000] [--out DIR]

Seeds: ``dev`` (311-313) are for trying changes out; ``report`` (301-303, the default) are the ones whose
figures are quoted -- nothing is tuned on them.

Per seed, a synthetic "user" hand: the default hand scaled by ``--size`` (1.1 = 10 % larger), every
segment then ~6 % off (normal, sd 6 %, clipped to +-15 %), and its own per-finger couplings (DIP/PIP
0.45-0.95, MP/PIP 0.55-1.2). Three profiles estimate the same rendered motions (``glovedrv render``
of the user hand, texture background, noise 2; ``glovedrv estimate``):

- matched: the user hand's own profile (the best any calibration could do);
- before: `glovedrv profile create` from the user's hand length and breadth;
- after: `glovedrv setup --source synthetic --synthetic-hand USER --measure-hand --yes`.

Each with its own table set (``--table-poses``, the same for all three). Scored as the hidden-finger
flexion joints (MP, PIP, DIP; thumb CM palmar, MP, IP of fingers whose tip is less than 35 % visible
in the truth) over the held part of open_to_fist (1.6-2.2 s), scissors (1.2-1.8 s) and grasp_ball
(1.2-2.4 s). It runs the commands, so it takes as long as three table builds and setups per seed
(minutes). The last lines give, per pose, the median over the seeds of after / matched.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

HOLDS = {"open_to_fist": (1.6, 2.2), "scissors": (1.2, 1.8), "grasp_ball": (1.2, 2.4)}
PROFILES = ("matched", "before", "after")
SEEDS = {"dev": (311, 312, 313), "report": (301, 302, 303)}


def user_hand(seed: int, size: float, path: Path) -> tuple[float, float]:
    from glovedrv.profile.io import load_hand_profile
    from glovedrv.profile.models import HandProfile
    from glovedrv.profile.scale import scaled

    rng = np.random.default_rng(seed)
    d = scaled(load_hand_profile("default_right"), 187.0 * size, 84.0 * size, name=f"user_{seed}").model_dump(
        mode="python")
    for g in d["fingers"].values():
        g["lengths_mm"] = {k: round(v * float(np.clip(rng.normal(1, 0.06), 0.85, 1.15)), 2)
                           for k, v in g["lengths_mm"].items()}
    d["coupling"] = {f: {"dip_from_pip": round(float(rng.uniform(0.45, 0.95)), 3),
                         "mp_from_pip": round(float(rng.uniform(0.55, 1.2)), 3)}
                     for f in ("index", "middle", "ring", "little")}
    HandProfile.model_validate(d)
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    a = d["anthropometry"]
    return a["hand_length_mm"], a["hand_breadth_mm"]


def hidden_mae(truth_file: Path, est_file: Path, hold: tuple[float, float]) -> float:
    errs = []
    with truth_file.open() as tf, est_file.open() as ef:
        for tl, el in zip(tf, ef, strict=False):
            t, e = json.loads(tl), json.loads(el)
            if not hold[0] <= t["t_motion_s"] <= hold[1]:
                continue
            for f, vis in t["tip_visible_fraction"].items():
                if vis < 0.35:
                    joints = ("cm_palmar", "mp", "ip") if f == "thumb" else ("mp_flex", "pip", "dip")
                    errs += [abs(t["angles_deg"][f][j] - e["angles_deg"][f][j]) for j in joints]
    return float(np.mean(errs)) if errs else float("nan")


def seeds_of(spec: str) -> tuple[int, ...]:
    """``dev``, ``report`` or a comma-separated list of seeds."""
    if spec in SEEDS:
        return SEEDS[spec]
    return tuple(int(x) for x in spec.split(","))


def bench_seed(seed: int, size: float, table_poses: int, out: Path) -> dict[str, list[float]]:
    """One user hand: per pose, the hidden-joint MAE of each of :data:`PROFILES` (printed as it goes)."""
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "GLOVEDRV_HOME": str(out / "home")}

    def run(*args: str) -> None:
        subprocess.run([sys.executable, "-m", "glovedrv", *args], env=env, check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)

    user = out / "user.yaml"
    length, breadth = user_hand(seed, size, user)
    tp, s = str(table_poses), str(seed)
    run("profile", "import", str(user), "--name", "matched", "--force")
    run("tables", "build", "--profile", "matched", "--poses", tp, "--no-progress")
    run("profile", "create", "before", "--hand-length", f"{length:g}", "--hand-breadth", f"{breadth:g}", "--force")
    run("tables", "build", "--profile", "before", "--poses", tp, "--no-progress")
    run("setup", "after", "--source", "synthetic", "--synthetic-hand", str(user), "--measure-hand", "--yes",
        "--table-poses", tp, "--seed", s, "--no-use", "--force")
    print(f"user hand seed {seed}: {length:.0f} x {breadth:.0f} mm; MAE of the hidden fingers' flexion joints, deg")
    print(f"{'pose':<14}" + "".join(f"{p:>9}" for p in PROFILES) + "  after/matched")
    rows: dict[str, list[float]] = {}
    for motion, hold in HOLDS.items():
        frames = out / f"render_{motion}"
        run("render", "--profile", str(user), "--motion", motion, "--out", str(frames), "--seed", s, "--noise", "2",
            "--background", "texture")
        row = []
        for p in PROFILES:
            est = out / f"estimate_{motion}_{p}.jsonl"
            with est.open("w") as fh:
                subprocess.run([sys.executable, "-m", "glovedrv", "estimate", "--profile", p, str(frames), "--json"],
                               env=env, check=True, stdout=fh, stderr=subprocess.DEVNULL)
            row.append(hidden_mae(frames / "truth.jsonl", est, hold))
        rows[motion] = row
        print(f"{motion:<14}" + "".join(f"{v:9.1f}" for v in row) + f"  {row[2] / row[0]:8.2f}x", flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="report", help="dev, report (default) or a comma-separated list")
    ap.add_argument("--seed", type=int, default=None, help="one seed (the same as --seeds N)")
    ap.add_argument("--size", type=float, default=1.1)
    ap.add_argument("--table-poses", type=int, default=20000)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    out = a.out or Path(tempfile.mkdtemp(prefix="bench_calibration_"))
    seeds = (a.seed,) if a.seed is not None else seeds_of(a.seeds)
    results = {seed: bench_seed(seed, a.size, a.table_poses, out / f"seed_{seed}") for seed in seeds}
    print(f"median over seeds {', '.join(map(str, seeds))}:")
    print(f"{'pose':<14}" + "".join(f"{p:>9}" for p in PROFILES) + "  after/matched")
    for motion in HOLDS:
        cols = np.array([results[sd][motion] for sd in seeds])
        med = np.median(cols, axis=0)
        ratio = float(np.median(cols[:, 2] / cols[:, 0]))
        print(f"{motion:<14}" + "".join(f"{v:9.1f}" for v in med) + f"  {ratio:8.2f}x")
    print(f"(work directory: {out})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
