"""The calibration steps of ``glovedrv setup`` (docs/setup.md): capture the calibration motion
(:mod:`glovedrv.setup.calibrate_hand`) and, once the profile's tables exist, rebuild its posture prior and
set each finger's curl range from the estimator's answers in the capture's open-hand and fist holds."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.setup.calibrate_hand import CALIBRATION_MOTION, CUES_S, calibration_frames, curl_ranges, phase_masks
from glovedrv.types import Frame

log = logging.getLogger(__name__)

Say = Callable[[str], None]

PROMPT = ("Calibration (17 s; follow the cues): with the tip markers in view, hold the open hand flat, spread "
          "and sweep the fingers sideways, bend each finger slowly on its own and straighten it, index to "
          "little, make a fist and hold it, open the hand and hold it.")


def capture_calibration(source: str, shown: HandProfile, hand: HandProfile, camera: CameraProfile, *, seed: int,
                        fps: float | None, say: Say) -> list[Frame]:
    """The calibration motion's frames: rendered for ``shown`` on the synthetic camera, else read from
    ``source`` for the motion's duration (the user follows :data:`PROMPT` and the timed cues)."""
    from glovedrv.render.motion import load_motion
    from glovedrv.setup.wizard import jitter_image, progress_bar, read_frames

    motion = load_motion(CALIBRATION_MOTION, shown)
    rate = float(fps or camera.fps)
    n = int(np.floor(motion.duration_s * rate + 1e-9)) + 1
    if source.startswith("synthetic"):
        frames = []
        with progress_bar(n, "calibration frames") as bar:
            for fr in calibration_frames(shown, camera, seed=seed, fps=rate, jitter=jitter_image):
                frames.append(fr)
                bar.update(1)
        say(f"calibration: {len(frames)} synthetic frames of {shown.name!r} performing the calibration motion")
        return frames
    cues = list(CUES_S)
    first_ns: list[int] = []

    def cue(fr: Frame) -> None:  # the next instructions whose time has come
        if not first_ns:
            first_ns.append(fr.timestamp_ns)
        t = (fr.timestamp_ns - first_ns[0]) / 1e9
        while cues and cues[0][0] <= t:
            say(f"  now: {cues.pop(0)[1]}")

    return read_frames(source, hand, camera, n, say=say, prompt=PROMPT, on_frame=cue)


def rebuild_priors(hand: HandProfile, camera: CameraProfile, say: Say) -> None:
    """Build (and cache) the posture model of the new geometry, with a progress bar; failures are reported
    and left to the daemon's fallback."""
    from glovedrv.setup.wizard import progress_bar
    from glovedrv.temporal.posture_model import LIBRARY_SIZE, is_cached, posture_model_for

    if is_cached(hand):
        return
    try:
        with progress_bar(LIBRARY_SIZE, "posture model", unit="posture") as bar:
            posture_model_for(hand, camera, progress=bar.update)
        say(f"priors: posture model of {hand.name!r} built and cached")
    except Exception as e:  # noqa: BLE001 - the estimator runs without it (docs/temporal.md)
        log.warning("posture model for %s: %s", hand.name, e)
        say(f"  warning: posture model not built ({e}); the daemon builds it on first use")


def step_curl_range(frames: list[Frame], hand: HandProfile, camera: CameraProfile, tables_dir: Path | None,
                    say: Say) -> tuple[HandProfile, list[str]]:
    """Estimate the capture with the finished profile; its open-hand and fist holds set ``curl_range``."""
    from glovedrv.hookspecs import ComponentContext
    from glovedrv.pipeline import build_pipeline
    from glovedrv.plugins import collect, get_plugin_manager
    from glovedrv.setup.wizard import progress_bar

    settings: dict[str, Any] = {"realtime": False}
    if tables_dir is not None:
        settings["tables"] = str(tables_dir)
    pipe = build_pipeline(ComponentContext(hand, camera, settings), collect(get_plugin_manager()))
    angles = []
    try:
        pipe.warm_up()
        with progress_bar(len(frames), "curl range") as bar:
            for fr in frames:
                angles.append(np.asarray(pipe.process(Frame(fr.image, fr.seq, fr.timestamp_ns, fr.source,
                                                            name=fr.name)).angles_deg, float))
                bar.update(1)
    finally:
        pipe.close()
    op, fist = phase_masks([fr.timestamp_ns for fr in frames])
    ranges, warnings = curl_ranges(np.array(angles), op, fist)
    for f, r in ranges.items():
        say(f"  {f:<6} curl 0 at {r['open_deg']:.0f} deg, 1 at {r['fist_deg']:.0f} deg of flexion")
    for w in warnings:
        say(f"  warning: {w}")
    say(f"curl range: set for {len(ranges)} of 5 fingers")
    data = hand.model_dump(mode="python")
    data["curl_range"] = ranges
    return HandProfile.model_validate(data), warnings
