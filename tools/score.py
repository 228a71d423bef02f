#!/usr/bin/env python3
"""Score `glovedrv estimate --json` output against ground truth (`glovedrv render ... --truth`).

    glovedrv render --profile default_right --motion open_to_fist --out /tmp/seq
    glovedrv estimate --profile default_right /tmp/seq --json > /tmp/est.jsonl
    python tools/score.py /tmp/est.jsonl /tmp/seq/truth.jsonl [--json] [--by KEY]

Frames are matched by ``seq`` (estimates without a matching truth line are counted and left out).
A finger is *hidden* in a frame when its tip marker is less than half visible in the truth
(``tip_visible_fraction`` < 0.5) -- the renderer's judgement, not the estimator's. Printed: mean
absolute error (deg) per finger and joint over hidden-finger frames and over all frames, the
overall hidden / all MAE, and how often each ``source`` answered a hidden finger. Frames the
estimator reported without a hand (``hand_present`` false) count separately and are not scored.
Exit status 2 when a file is missing or a line is not valid JSON (named with its line number).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

FINGERS = ("thumb", "index", "middle", "ring", "little")
JOINTS = {"thumb": ("cm_palmar", "cm_radial", "mp", "ip"), **{f: ("mp_flex", "mp_abd", "pip", "dip")
                                                               for f in FINGERS[1:]}}
HIDDEN_BELOW = 0.5  # tip_visible_fraction under this: the finger counts as hidden


class ScoreError(Exception):
    pass


def read_jsonl(path: Path) -> list[dict]:
    if not path.is_file():
        raise ScoreError(f"{path}: no such file")
    out = []
    with path.open(encoding="utf-8") as fh:
        for n, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as e:
                raise ScoreError(f"{path}:{n}: not valid JSON ({e.msg})") from None
            if not isinstance(obj, dict):
                raise ScoreError(f"{path}:{n}: expected a JSON object per line")
            out.append(obj)
    return out


def angles(obj: dict, where: str) -> np.ndarray:
    try:
        return np.array([[float(obj["angles_deg"][f][j]) for j in JOINTS[f]] for f in FINGERS])
    except (KeyError, TypeError, ValueError) as e:
        raise ScoreError(f"{where}: angles_deg is incomplete ({type(e).__name__}: {e})") from None


def score(estimates: list[dict], truths: list[dict]) -> dict:
    by_seq = {int(t.get("seq", i)): t for i, t in enumerate(truths)}
    err, hidden, sources = [], [], Counter()
    unmatched = no_hand = 0
    for i, e in enumerate(estimates):
        t = by_seq.get(int(e.get("seq", i)))
        if t is None:
            unmatched += 1
            continue
        if not e.get("hand_present", True):
            no_hand += 1
            continue
        d = np.abs(angles(e, f"estimate seq {e.get('seq', i)}") - angles(t, f"truth seq {t.get('seq', i)}"))
        vis = t.get("tip_visible_fraction", {})
        h = np.array([float(vis.get(f, 1.0)) < HIDDEN_BELOW for f in FINGERS])
        for k, f in enumerate(FINGERS):
            if h[k]:
                sources[str(e.get("fingers", {}).get(f, {}).get("source", "?"))] += 1
        err.append(d)
        hidden.append(h)
    if not err:
        raise ScoreError("no estimate matched a truth line (compare the seq numbers of both files)")
    d, h = np.array(err), np.array(hidden)
    per = {}
    for k, f in enumerate(FINGERS):
        per[f] = {"all": dict(zip(JOINTS[f], d[:, k].mean(0).round(3).tolist(), strict=True)),
                  "hidden": (dict(zip(JOINTS[f], d[h[:, k], k].mean(0).round(3).tolist(), strict=True))
                             if h[:, k].any() else None),
                  "hidden_frames": int(h[:, k].sum())}
    hid = d[h]  # (n_hidden_finger_frames, 4)
    return {"frames": len(err), "unmatched": unmatched, "no_hand": no_hand,
            "hidden_mae_deg": round(float(hid.mean()), 3) if hid.size else None,
            "all_mae_deg": round(float(d.mean()), 3), "hidden_finger_frames": int(h.sum()),
            "hidden_sources": dict(sources), "fingers": per}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("estimates", type=Path, help="JSON lines from `glovedrv estimate --json`")
    ap.add_argument("truth", type=Path, help="truth.jsonl from `glovedrv render --motion ... --out DIR`")
    ap.add_argument("--json", action="store_true", help="print the result as one JSON object")
    ap.add_argument("--by", metavar="KEY", help="also score each group of truth lines with the same KEY value "
                                                "(e.g. a pose-set or motion name the renderer wrote)")
    args = ap.parse_args(argv)
    try:
        est, truth = read_jsonl(args.estimates), read_jsonl(args.truth)
        r = score(est, truth)
        groups = {}
        if args.by:
            names = sorted({str(t.get(args.by)) for t in truth})
            for g in names:
                part = [t for t in truth if str(t.get(args.by)) == g]
                seqs = {int(t.get("seq", -1)) for t in part}
                groups[g] = score([e for e in est if int(e.get("seq", -2)) in seqs], part)
    except ScoreError as e:
        print(f"score: {e}", file=sys.stderr)
        return 2
    if groups:
        r["groups"] = {g: {k: v for k, v in x.items() if k != "fingers"} for g, x in groups.items()}
    if args.json:
        print(json.dumps(r))
        return 0
    print(f"{r['frames']} frames scored ({r['no_hand']} without a hand, {r['unmatched']} without truth); "
          f"{r['hidden_finger_frames']} hidden finger-frames")
    hm = r["hidden_mae_deg"]
    print(f"MAE hidden {hm if hm is not None else '-'} deg, all {r['all_mae_deg']} deg")
    print(f"{'finger':8} {'hidden':>7} {'all':>6}  per joint (hidden, else all)")
    for f in FINGERS:
        p = r["fingers"][f]
        part = p["hidden"] or p["all"]
        hid = f"{np.mean(list(p['hidden'].values())):7.2f}" if p["hidden"] else f"{'-':>7}"
        print(f"{f:8} {hid} {np.mean(list(p['all'].values())):6.2f}  "
              + " ".join(f"{j} {v:.1f}" for j, v in part.items()))
    print(f"hidden fingers answered by: {r['hidden_sources']}")
    for g, x in r.get("groups", {}).items():
        hm = x["hidden_mae_deg"]
        print(f"{args.by} {g}: {x['frames']} frames, MAE hidden {hm if hm is not None else '-'} deg, "
              f"all {x['all_mae_deg']} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
