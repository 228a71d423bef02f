#!/usr/bin/env python3
"""Record reference estimates for tests/test_estimates_recorded.py.

Two streams, each stored as the front end's features (so the test needs no rendering) and the
estimates the pipeline gave for them:

- ``heldout``: ``glovedrv.bench.heldout``'s motions with its seed-11 hand and imaging, every third
  frame, estimated with the ``thesis`` and the ``best`` policy, output filter off (the bench
  measures the estimator's output);
- ``demo``: the daemon's default motion (``--source synthetic``, ``demo``), every second frame,
  through the pipeline as ``glovedrv run`` builds it (policy ``best``, filter on).

The posture prior uses a small library (``POSTURE_N`` postures) built in the test itself, so the
references do not depend on the user's posture-model cache.

    python tools/record_estimates.py          # rewrites tests/data/estimates_*.{pkl.gz,npz}

Rerun only when a change of the estimates is intended, and say why in the commit.
"""

from __future__ import annotations

import gzip
import pickle
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from estimates_replay import (  # noqa: E402
    DATA,
    FEATURES_FILE,
    HELDOUT_SEED,
    HELDOUT_STEP,
    REFERENCE_FILE,
    estimate_stream,
    posture_model,
    profiles,
)


def heldout_features() -> dict[str, list]:
    from glovedrv.bench import heldout as bh

    hand, cam = profiles()
    out = {}
    for name in bh.MOTIONS:
        frames = bh.render_features(name, HELDOUT_SEED, hand, cam, False, bh.CACHE)
        out[name] = [replace(f, mask=None, timings_ms={}) for f, _ in frames[::HELDOUT_STEP]]
    return out


def demo_features() -> list:
    from glovedrv.capture.synthetic import make_source
    from glovedrv.features.frontend import FrontEnd
    from glovedrv.hookspecs import ComponentContext

    hand, cam = profiles()
    fe = FrontEnd(hand, cam)
    feats = []
    with make_source("demo", ComponentContext(hand, cam, {})) as src:
        seq = 0
        while True:
            frame = src.read()
            if frame is None:
                break
            if seq % 2 == 0:
                feats.append(replace(fe.extract(frame), mask=None, timings_ms={}))
            seq += 1
    return feats


def main() -> int:
    DATA.mkdir(parents=True, exist_ok=True)
    streams = {f"heldout/{k}": v for k, v in heldout_features().items()}
    streams["demo"] = demo_features()
    with gzip.open(FEATURES_FILE, "wb", compresslevel=9) as fh:
        pickle.dump(streams, fh, protocol=pickle.HIGHEST_PROTOCOL)
    model = posture_model()
    arrays: dict[str, np.ndarray] = {}
    for key, feats in streams.items():
        runs = [("demo", "best", True)] if key == "demo" else [(key, "thesis", False), (key, "best", False)]
        for _, policy, filtering in runs:
            angles, sources = estimate_stream(feats, policy, filtering, model)
            arrays[f"{key}|{policy}|angles"] = angles
            arrays[f"{key}|{policy}|sources"] = sources
    np.savez_compressed(REFERENCE_FILE, **arrays)
    print(f"{FEATURES_FILE}: {FEATURES_FILE.stat().st_size} B; {REFERENCE_FILE}: {REFERENCE_FILE.stat().st_size} B")
    return 0


if __name__ == "__main__":
    sys.exit(main())
