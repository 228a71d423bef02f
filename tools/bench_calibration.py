"""A hand with its own proportions, before and after `glovedrv setup`: hidden-joint MAE at held poses.

    python tools/bench_calibration.py [--seeds report|dev|301,302] [--size 1.1] [--table-poses 20000] [--out DIR]
                                      [--joints] [--profiles after --out DIR-OF-AN-EARLIER-RUN]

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

Per seed it also prints what the setup fitted against the user hand's truth: every segment's length, each
long finger's knuckle position and couplings (``fitted / true``). ``--joints`` adds, per pose and profile,
each hidden finger's signed mean error per flexion joint (estimate - truth, degrees). ``--profiles`` rebuilds
only the profiles named and reads the others' estimates from ``--out`` (a directory of an earlier run with
the same seeds, size and table poses). The setup's own output is kept in ``<out>/seed_N/setup.log``.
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


def hidden_errors(truth_file: Path, est_file: Path, hold: tuple[float, float]) -> dict[tuple[str, str], list[float]]:
    """Per (finger, joint) of the hidden fingers' flexion joints, the signed errors (estimate - truth, deg)
    over the held frames."""
    out: dict[tuple[str, str], list[float]] = {}
    with truth_file.open() as tf, est_file.open() as ef:
        for tl, el in zip(tf, ef, strict=False):
            t, e = json.loads(tl), json.loads(el)
            if not hold[0] <= t["t_motion_s"] <= hold[1]:
                continue
            for f, vis in t["tip_visible_fraction"].items():
                if vis < 0.35:
                    joints = ("cm_palmar", "mp", "ip") if f == "thumb" else ("mp_flex", "pip", "dip")
                    for j in joints:
                        out.setdefault((f, j), []).append(e["angles_deg"][f][j] - t["angles_deg"][f][j])
    return out


def hidden_mae(truth_file: Path, est_file: Path, hold: tuple[float, float]) -> float:
    errs = [abs(x) for v in hidden_errors(truth_file, est_file, hold).values() for x in v]
    return float(np.mean(errs)) if errs else float("nan")


def joint_line(errors: dict[tuple[str, str], list[float]]) -> str:
    """``index mp/pip/dip -6/-4/-24 ...``: each hidden finger's signed mean error per flexion joint."""
    by: dict[str, list[str]] = {}
    for (f, _), v in errors.items():
        by.setdefault(f, []).append(f"{np.mean(v):+.0f}")
    return "  ".join(f"{f} {'/'.join(v)}" for f, v in by.items())


def geometry_lines(user_file: Path, fitted_file: Path) -> list[str]:
    """What the setup fitted against the user hand's truth: per finger the segment lengths (fitted / true mm
    and the relative error), the knuckle's offset (mm) and the long fingers' couplings."""
    u, a = (yaml.safe_load(p.read_text()) for p in (user_file, fitted_file))
    lines = []
    for f, gu in u["fingers"].items():
        lu, la = gu["lengths_mm"], a["fingers"][f]["lengths_mm"]
        segs = "  ".join(f"{k} {la[k]:.1f}/{lu[k]:.1f} ({la[k] / lu[k] - 1:+.1%})" for k in lu)
        off = float(np.linalg.norm(np.subtract(a["fingers"][f]["base_mm"], gu["base_mm"])))
        line = f"  {f:<6} {segs}  total {sum(la.values()) / sum(lu.values()) - 1:+.1%}  knuckle {off:.1f} mm off"
        if f != "thumb":
            cu, ca = ((d.get("coupling") or {}).get(f) or {} for d in (u, a))
            line += "  MP/PIP {} / {}  DIP/PIP {} / {}".format(
                *(f"{c.get(k):.2f}" if c.get(k) is not None else "-" for k in ("mp_from_pip", "dip_from_pip")
                  for c in (ca, cu)))
        lines.append(line)
    return lines


def seeds_of(spec: str) -> tuple[int, ...]:
    """``dev``, ``report`` or a comma-separated list of seeds."""
    if spec in SEEDS:
        return SEEDS[spec]
    return tuple(int(x) for x in spec.split(","))


def bench_seed(seed: int, size: float, table_poses: int, out: Path, build: tuple[str, ...] = PROFILES,
               joints: bool = False) -> dict[str, list[float]]:
    """One user hand: per pose, the hidden-joint MAE of each of :data:`PROFILES` (printed as it goes); only
    the profiles in ``build`` are made and estimated, the others' estimates are read from ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "GLOVEDRV_HOME": str(out / "home")}

    def run(*args: str) -> None:
        subprocess.run([sys.executable, "-m", "glovedrv", *args], env=env, check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)

    user = out / "user.yaml"
    length, breadth = user_hand(seed, size, user)
    tp, s = str(table_poses), str(seed)
    if "matched" in build:
        run("profile", "import", str(user), "--name", "matched", "--force")
        run("tables", "build", "--profile", "matched", "--poses", tp, "--no-progress")
    if "before" in build:
        run("profile", "create", "before", "--hand-length", f"{length:g}", "--hand-breadth", f"{breadth:g}",
            "--force")
        run("tables", "build", "--profile", "before", "--poses", tp, "--no-progress")
    if "after" in build:
        with (out / "setup.log").open("w") as log:
            subprocess.run([sys.executable, "-m", "glovedrv", "setup", "after", "--source", "synthetic",
                            "--synthetic-hand", str(user), "--measure-hand", "--yes", "--table-poses", tp, "--seed",
                            s, "--no-use", "--force"], env=env, check=True, stdout=log,
                           stderr=subprocess.STDOUT)
    print(f"user hand seed {seed}: {length:.0f} x {breadth:.0f} mm; setup fitted / true:")
    print("\n".join(geometry_lines(user, out / "home" / "hands" / "after.yaml")))
    print("MAE of the hidden fingers' flexion joints, deg")
    print(f"{'pose':<14}" + "".join(f"{p:>9}" for p in PROFILES) + "  after/matched")
    rows: dict[str, list[float]] = {}
    for motion, hold in HOLDS.items():
        frames = out / f"render_{motion}"
        if not (frames / "truth.jsonl").exists():
            run("render", "--profile", str(user), "--motion", motion, "--out", str(frames), "--seed", s, "--noise",
                "2", "--background", "texture")
        row, detail = [], []
        for p in PROFILES:
            est = out / f"estimate_{motion}_{p}.jsonl"
            if p in build:
                with est.open("w") as fh:
                    subprocess.run([sys.executable, "-m", "glovedrv", "estimate", "--profile", p, str(frames),
                                    "--json"], env=env, check=True, stdout=fh, stderr=subprocess.DEVNULL)
            errors = hidden_errors(frames / "truth.jsonl", est, hold) if est.exists() else {}
            row.append(float(np.mean([abs(x) for v in errors.values() for x in v])) if errors else float("nan"))
            detail.append(f"  {p:<8} {joint_line(errors)}")
        rows[motion] = row
        print(f"{motion:<14}" + "".join(f"{v:9.1f}" for v in row) + f"  {row[2] / row[0]:8.2f}x", flush=True)
        if joints:
            print("\n".join(detail), flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="report", help="dev, report (default) or a comma-separated list")
    ap.add_argument("--seed", type=int, default=None, help="one seed (the same as --seeds N)")
    ap.add_argument("--size", type=float, default=1.1)
    ap.add_argument("--table-poses", type=int, default=20000)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--joints", action="store_true", help="per pose and profile, each hidden finger's signed "
                    "mean error per flexion joint")
    ap.add_argument("--profiles", default=",".join(PROFILES),
                    help="the profiles to make and estimate (the others' estimates are read from --out)")
    a = ap.parse_args()
    build = tuple(p for p in a.profiles.split(",") if p)
    if set(build) - set(PROFILES):
        ap.error(f"--profiles: choose from {', '.join(PROFILES)}")
    if set(build) != set(PROFILES) and a.out is None:
        ap.error("--profiles needs --out (the directory of an earlier run holding the other profiles' estimates)")
    out = a.out or Path(tempfile.mkdtemp(prefix="bench_calibration_"))
    seeds = (a.seed,) if a.seed is not None else seeds_of(a.seeds)
    results = {seed: bench_seed(seed, a.size, a.table_poses, out / f"seed_{seed}", build, a.joints) for seed in seeds}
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
