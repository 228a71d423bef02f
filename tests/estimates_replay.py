"""Replays recorded front-end features through the pipeline (tests/test_estimates_recorded.py,
tools/record_estimates.py): the pipeline as ``glovedrv run`` builds it, its front end replaced by one
that returns the recorded features of each frame."""

from __future__ import annotations

import gzip
import pickle
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from glovedrv.joints import FINGERS
from glovedrv.profile.io import load_camera_profile, load_hand_profile
from glovedrv.types import Features, Frame

DATA = Path(__file__).resolve().parent / "data"
FEATURES_FILE = DATA / "estimates_features.pkl.gz"
REFERENCE_FILE = DATA / "estimates_reference.npz"
HELDOUT_SEED = 11
HELDOUT_STEP = 3  # every third frame of glovedrv.bench.heldout's motions
POSTURE_N, POSTURE_SEED = 300, 5  # the posture prior's library: small, built in a second

_IMAGE = np.zeros((1, 1, 3), np.uint8)


@lru_cache(maxsize=1)
def profiles() -> tuple[Any, Any]:
    return load_hand_profile("default_right"), load_camera_profile("webcam_640x480")


@lru_cache(maxsize=1)
def posture_model() -> Any:
    from glovedrv.temporal.posture_model import build_posture_model

    hand, cam = profiles()
    return build_posture_model(hand, cam, n=POSTURE_N, seed=POSTURE_SEED)


def load_streams() -> dict[str, list[Features]]:
    with gzip.open(FEATURES_FILE, "rb") as fh:
        return pickle.load(fh)


class Replay:
    """A front end that answers each frame with its recorded features (looked up by ``seq``)."""

    name = "replay"

    def __init__(self) -> None:
        self.by_seq: dict[int, Features] = {}

    def extract(self, frame: Frame) -> Features:
        return self.by_seq[frame.seq]

    def reset(self) -> None:
        pass


def estimate_stream(feats: list[Features], policy: str, filtering: bool, model: Any) -> tuple[np.ndarray, np.ndarray]:
    """(angles (N, 5, 4) degrees, sources (N, 5) str) of the pipeline on ``feats``, frame by frame."""
    from glovedrv.hookspecs import ComponentContext, hookimpl
    from glovedrv.pipeline import build_pipeline
    from glovedrv.plugins import collect, get_plugin_manager, register_inline

    replay = Replay()

    class ReplayPlugin:
        @hookimpl
        def glovedrv_register_feature_extractors(self, register: Any) -> None:
            register("replay", lambda ctx: replay)

    pm = get_plugin_manager(load_entrypoints=False)
    register_inline(pm, ReplayPlugin(), "replay")
    hand, cam = profiles()
    settings: dict[str, Any] = {"policy": policy, "extractor": "replay", "posture_model": model}
    if not filtering:
        settings["filter"] = False
    pipe = build_pipeline(ComponentContext(hand, cam, settings), collect(pm))
    pipe.warm_up()
    angles, sources = [], []
    for f in feats:
        replay.by_seq[f.seq] = f
        est = pipe.process(Frame(_IMAGE, f.seq, f.timestamp_ns))
        angles.append(est.angles_deg)
        sources.append([est.fingers[n].source for n in FINGERS])
    pipe.close()
    return np.array(angles, dtype=np.float64), np.array(sources, dtype="U24")
