"""``glovedrv setup NAME``: the step sequence that builds a user's profile (docs/setup.md).

Steps, each driven by :class:`SetupOptions` (the CLI fills it from flags; prompts only fill what a
flag left open, and only when stdin is a terminal):

1. camera  -- ``--camera C`` accepts an existing camera profile (default: the current one, else
   ``webcam_640x480``, uncalibrated); ``--calibrate`` calibrates from ChArUco board views
   (:mod:`glovedrv.setup.calibration`), saving camera profile ``<NAME>-camera``;
2. capture -- frames of the open hand from ``--source`` (the synthetic camera renders a flat hand
   whose fingers sweep sideways, under varied brightness and noise);
3. colors  -- each tip marker's HSV range learned from those frames (:mod:`glovedrv.setup.colors`);
4. hand    -- ``--hand-length/--hand-breadth`` (anthropometric scaling) or ``--measure-hand``
   (:mod:`glovedrv.setup.handmeasure`), else the starting profile's geometry;
5. calibrate -- on by default (``--no-calibrate-hand`` skips it): the built-in ``calibration`` motion
   captured (rendered for ``--synthetic-hand`` on the synthetic camera; :mod:`glovedrv.setup.calibrate_hand`);
   its open flat hand fits the hand's scale and finger lengths (:mod:`glovedrv.setup.calibrate_size`)
   and its fist each long finger's MP vs PIP coupling (:mod:`glovedrv.setup.calibrate_coupling`)
   before the tables are built; after the tables, the posture prior is rebuilt for the final geometry and
   each finger's curl range set from the capture's open hand and fist;
6. tables  -- the table set rendered for the final hand (``glovedrv.estimation.tablegen``), stored in
   the profile store's ``tables/<NAME>/``, the profile's ``tables:`` key pointing at it;
7. save    -- the profile written atomically into the store and made current (with the camera).
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.errors import CaptureError, TableError, UsageError
from glovedrv.joints import FINGERS
from glovedrv.pose import Pose, WristPose
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.profile.scale import scaled
from glovedrv.profile.store import ProfileStore, check_name, mirrored
from glovedrv.types import Frame

log = logging.getLogger(__name__)

Say = Callable[[str], None]


@dataclass(frozen=True)
class SetupOptions:
    name: str
    source: str = "synthetic"  # synthetic | camera:N | video:PATH | images:DIR
    camera: str | None = None  # camera profile to accept (name or file)
    calibrate: bool = False
    hand: str = "right"
    start_from: str | None = None  # starting hand profile (default: default_<hand>)
    hand_length_mm: float | None = None
    hand_breadth_mm: float | None = None
    measure_hand: bool = False
    learn_colors: bool = True
    frames: int = 36  # hand frames to capture
    tables: bool = True
    table_poses: int | None = None  # None: the table generator's default
    workers: int | None = None
    synthetic_hand: str | None = None  # the hand the synthetic camera shows (default: the starting profile)
    calibrate_hand: bool = True  # the calibration motion: per-finger lengths, couplings and curl range
    calibration_fps: float | None = None  # frames per second of the calibration capture (default the camera's)
    seed: int = 0
    force: bool = False
    make_current: bool = True
    preview: int | None = None  # port: framing check and colour picking on the live-view page (glovedrv.preview)


@dataclass
class SetupResult:
    profile: HandProfile
    camera: CameraProfile
    profile_path: Path
    tables_dir: Path | None
    notes: list[str] = field(default_factory=list)


# ------------------------------------------------------------------ synthetic frames


def synthetic_setup_frames(hand: HandProfile, camera: CameraProfile, n: int, *, seed: int = 0,
                           brightness: tuple[float, float] = (0.65, 1.35), noise: tuple[float, float] = (1.0, 4.0),
                           abd_deg: float = 22.0, tilt_deg: float = 8.0) -> Iterator[Frame]:
    """What a user doing the setup motion shows the camera: the flat open hand, fingers straight and
    sweeping sideways (MP abduction -abd..+abd and back), the wrist wandering and tilting a little,
    under lighting that varies from frame to frame (gain and sensor noise), on a cluttered background.
    Frames carry the renderer's ground truth."""
    from glovedrv.render import RenderOptions, SyntheticCamera

    rng = np.random.default_rng(seed)
    cam = SyntheticCamera(hand, camera, RenderOptions(seed=seed, background="texture"))
    fps = camera.fps
    for i in range(n):
        phase = 2 * np.pi * i / max(n, 1)
        a = np.zeros((5, 4))
        a[1:, 1] = abd_deg * np.sin(phase)
        wrist = WristPose((float(rng.uniform(-25, 25)), float(rng.uniform(35, 60)), float(rng.uniform(380, 460))),
                          (float(rng.uniform(-tilt_deg, tilt_deg)), float(rng.uniform(-tilt_deg, tilt_deg)),
                           float(rng.uniform(-10, 10))))
        res = cam.render(Pose(a, wrist, hand.hand), seq=i)
        img = jitter_image(res.image, rng, brightness, noise)
        yield Frame(img, i, round(i / fps * 1e9), "synthetic:setup", truth=dict(res.truth), name=f"setup_{i:04d}")


def jitter_image(image: npt.NDArray[np.uint8], rng: np.random.Generator,
                 brightness: tuple[float, float] = (0.65, 1.35),
                 noise: tuple[float, float] = (1.0, 4.0)) -> npt.NDArray[np.uint8]:
    """A rendered frame under lighting that varies from frame to frame: a random gain and sensor noise."""
    img = cv2.convertScaleAbs(image, alpha=float(rng.uniform(*brightness)))
    sigma = float(rng.uniform(*noise))
    return np.clip(img + rng.normal(0.0, sigma, img.shape), 0, 255).astype(np.uint8)


def synthetic_board_frames(camera: CameraProfile, n: int = 12, *, seed: int = 0) -> Iterator[Frame]:
    """Rendered ChArUco board views as the given (true) camera would see them (for ``--calibrate``)."""
    from glovedrv.setup.calibration import BoardSpec, board_pose, render_board_view

    spec = BoardSpec()
    rng = np.random.default_rng(seed)
    i = camera.intrinsics
    k = np.array([[i.fx, 0, i.cx], [0, i.fy, i.cy], [0, 0, 1.0]])
    for j in range(n):
        rot, t = board_pose(float(rng.uniform(-30, 30)), float(rng.uniform(-30, 30)), float(rng.uniform(-20, 20)),
                            (float(rng.uniform(-30, 30)), float(rng.uniform(-20, 20)), float(rng.uniform(380, 520))),
                            spec)
        g = render_board_view(spec, k, (camera.width, camera.height), rot, t, distortion=camera.distortion,
                              noise_sigma=1.5, seed=seed + j)
        yield Frame(cv2.cvtColor(g, cv2.COLOR_GRAY2BGR), j, 0, "synthetic:board", name=f"board_{j:02d}")


# ------------------------------------------------------------------ helpers


def _tty() -> bool:
    try:
        return sys.stdin.isatty()
    except (AttributeError, ValueError):
        return False


def ask(question: str, default: str = "") -> str:
    """Ask on the terminal (only called when stdin is a TTY); empty answer = ``default``."""
    try:
        ans = input(f"{question} [{default}] " if default else f"{question} ")
    except EOFError:
        return default
    return ans.strip() or default


def progress_bar(total: int, desc: str, unit: str | None = None) -> Any:
    """A tqdm bar on stderr (off when stderr is not a terminal)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit or ("pose" if "table" in desc else "frame"), disable=None,
                leave=False, file=sys.stderr)


def _context(hand: HandProfile, camera: CameraProfile) -> Any:
    from glovedrv.hookspecs import ComponentContext

    return ComponentContext(hand, camera, {"loop": False, "realtime": False})


def read_frames(spec: str, hand: HandProfile, camera: CameraProfile, n: int, *, say: Say,
                prompt: str = "", on_frame: Callable[[Frame], None] | None = None) -> list[Frame]:
    """``n`` frames from a capture source (``camera:``, ``video:``, ``images:``, a plugin's scheme);
    ``on_frame`` sees each frame as it arrives (e.g. to cue the user)."""
    from glovedrv.plugins import collect, get_plugin_manager

    source = collect(get_plugin_manager()).source(spec, _context(hand, camera))
    if prompt and _tty() and spec.startswith("camera"):
        ask(f"{prompt} Press Enter to start.")
    frames: list[Frame] = []
    source.open()
    try:
        with progress_bar(n, "capture") as bar:
            misses = 0
            while len(frames) < n and misses < 50:
                fr = source.read(1.0)
                if fr is None:
                    from glovedrv.interfaces import SourceState

                    if source.state in (SourceState.ENDED, SourceState.FAILED, SourceState.CLOSED):
                        break
                    misses += 1
                    continue
                frames.append(fr)
                if on_frame is not None:
                    on_frame(fr)
                bar.update(1)
    finally:
        source.close()
    if not frames:
        raise CaptureError(f"--source {spec}: no frames (check the device / path)")
    say(f"  captured {len(frames)} frames from {spec}")
    return frames


# ------------------------------------------------------------------ the steps


def step_camera(opts: SetupOptions, store: ProfileStore, say: Say) -> tuple[CameraProfile, str]:
    """The camera profile to use and the store name to select it by."""
    from glovedrv.profile.io import load_camera_profile
    from glovedrv.profile.store import looks_like_path

    base_name = opts.camera or store.current().camera
    if opts.calibrate:
        from glovedrv.setup.calibration import (
            LIVE_VIEWS,
            BoardSpec,
            calibrate,
            calibrate_from_source,
            detect_board,
            select_views,
        )

        spec = BoardSpec()
        true_cam = load_camera_profile(base_name)
        if opts.source.startswith("synthetic"):
            views = select_views(detect_board(f.image, spec, name=f.name)
                                 for f in synthetic_board_frames(true_cam, seed=opts.seed))
            cal = calibrate(views, spec)
        else:
            from glovedrv.plugins import collect, get_plugin_manager

            source = collect(get_plugin_manager()).source(opts.source, _context(_starting_profile(opts, store),
                                                                                 true_cam))
            if _tty() and opts.source.startswith("camera"):
                ask("Show the printed board (`glovedrv print board --out board.pdf`), tilting it between views. "
                    "Press Enter to start.")
            source.open()
            try:
                if opts.preview is not None:  # the board's detections live on the page (docs/preview.md)
                    from glovedrv.preview import PreviewServer
                    from glovedrv.preview.setup_view import board_publisher

                    with PreviewServer(opts.preview) as srv:
                        say(f"camera: the board's detections live at {srv.url}")
                        cal = calibrate_from_source(source, spec, on_frame=board_publisher(srv.hub, LIVE_VIEWS))
                else:
                    cal = calibrate_from_source(source, spec)
            finally:
                source.close()
        cam_name = check_name(f"{opts.name}-camera")
        prof = cal.camera_profile(cam_name, fps=true_cam.fps,
                                  device=_device_of(opts.source) if opts.source.startswith("camera") else None)
        store.save(prof, force=opts.force)
        say(f"camera: calibrated {cam_name!r} from {cal.views_used} views (RMS {cal.rms_px:.3f} px, "
            f"fx {cal.fx:.1f}, fy {cal.fy:.1f})")
        return prof, cam_name
    cam = load_camera_profile(base_name)
    sel = base_name
    device = _device_of(opts.source) if opts.source.startswith("camera") else None
    if device is not None and device != cam.device:  # remember the camera the setup was done with
        sel = check_name(f"{opts.name}-camera")
        cam = cam.model_copy(update={"name": sel, "device": device})
        store.save(cam, force=opts.force)
    elif looks_like_path(base_name):  # a file: copy it into the store so it can be selected by name
        sel = store.import_file(base_name, kind="camera", force=opts.force).stem
    say(f"camera: using {cam.name!r} ({'calibrated' if cam.calibrated else 'uncalibrated default'}, "
        f"{cam.width}x{cam.height})")
    return cam, sel


def _device_of(spec: str) -> str | int | None:
    rest = spec.partition(":")[2]
    return int(rest) if rest.isdigit() else (rest or None)


def _starting_profile(opts: SetupOptions, store: ProfileStore) -> HandProfile:
    name = opts.start_from or f"default_{opts.hand}"
    prof = store.load(name, "hand")
    assert isinstance(prof, HandProfile)
    return mirrored(prof, opts.hand)


def shown_hand(opts: SetupOptions, hand: HandProfile, store: ProfileStore) -> HandProfile:
    """The hand the synthetic camera shows: ``--synthetic-hand`` (a name or file), else ``hand``."""
    if not opts.synthetic_hand:
        return hand
    p = store.load(opts.synthetic_hand, "hand")
    assert isinstance(p, HandProfile)
    return p


def capture_hand_frames(opts: SetupOptions, hand: HandProfile, camera: CameraProfile, store: ProfileStore,
                        say: Say) -> list[Frame]:
    if opts.source.startswith("synthetic"):
        shown = shown_hand(opts, hand, store)
        frames = []
        with progress_bar(opts.frames, "render") as bar:
            for fr in synthetic_setup_frames(shown, camera, opts.frames, seed=opts.seed):
                frames.append(fr)
                bar.update(1)
        say(f"capture: {len(frames)} synthetic frames of {shown.name!r}'s open hand, fingers sweeping sideways")
        return frames
    return read_frames(opts.source, hand, camera, opts.frames, say=say,
                       prompt="Hold your open hand flat, back to the camera, all markers in view; keep the "
                              "fingers straight and sweep them slowly left and right.")


def detect_markers(frames: list[Frame], hand: HandProfile, camera: CameraProfile) -> list[Any]:
    from glovedrv.features.aruco import MarkerDetector

    md = MarkerDetector(hand, camera)
    prev = None
    out = []
    for fr in frames:
        m = md.detect(cv2.cvtColor(fr.image, cv2.COLOR_BGR2GRAY), prev)
        out.append(m)
        prev = m if m is not None else prev
    return out


def step_colors(frames: list[Frame], markers: list[Any], hand: HandProfile, camera: CameraProfile,
                say: Say) -> tuple[HandProfile, list[str]]:
    from glovedrv.features.aruco import camera_matrix
    from glovedrv.setup.colors import apply_colors, learn_colors

    w = frames[0].image.shape[1]
    rep = learn_colors(((f.image, m) for f, m in zip(frames, markers, strict=True)), hand,
                       camera_matrix(camera, w))
    if rep.frames_used == 0:
        raise CaptureError("colors: the back-of-hand ArUco marker was not found in any frame (is it in view, "
                           f"{hand.markers.aruco.dictionary} id {hand.markers.aruco.id}, well lit?)")
    ranges = {f: c.hsv_range for f, c in rep.colors.items() if c.hsv_range is not None}
    for f in FINGERS:
        c = rep.colors[f]
        if c.hsv_range is not None:
            r = c.hsv_range
            say(f"  {f:<6} H {r.low[0]:>3}..{r.high[0]:<3} S >= {r.low[1]:<3} V >= {r.low[2]:<3} "
                f"({c.samples} px in {c.frames} frames)")
    for wmsg in rep.warnings:
        say(f"  warning: {wmsg}")
    say(f"colors: learned {len(ranges)} of 5 marker colours from {rep.frames_used} frames")
    return apply_colors(hand, ranges), rep.warnings


def step_hand(opts: SetupOptions, frames: list[Frame] | None, markers: list[Any] | None, hand: HandProfile,
              camera: CameraProfile, say: Say) -> tuple[HandProfile, list[str]]:
    if opts.hand_length_mm is not None and opts.hand_breadth_mm is not None:
        out = scaled(hand, opts.hand_length_mm, opts.hand_breadth_mm, name=opts.name)
        out = out.model_copy(update={"description": f"set up by glovedrv setup: hand length "
                                                    f"{opts.hand_length_mm:g} mm, breadth {opts.hand_breadth_mm:g} mm "
                                                    f"(scaled from {hand.name!r})"})
        say(f"hand: scaled from length {opts.hand_length_mm:g} mm, breadth {opts.hand_breadth_mm:g} mm")
        return out, []
    if not opts.measure_hand or frames is None or markers is None:
        say(f"hand: kept the geometry of {hand.name!r} (give --hand-length/--hand-breadth or --measure-hand)")
        return hand.model_copy(update={"name": opts.name}), []
    from glovedrv.features import FrontEnd
    from glovedrv.features.aruco import camera_matrix
    from glovedrv.setup.handmeasure import Observation, measure_hand

    fe = FrontEnd(hand, camera, {"denoise.scale": 1})
    obs = []
    for fr in frames:
        feats = fe.extract(fr)
        if feats.marker is not None:
            obs.append(Observation(feats.marker, feats.tips_px, feats.mask))
    if len(obs) < 4:
        raise CaptureError(f"hand: the ArUco marker was found in only {len(obs)} frames (need 4 or more)")
    w = frames[0].image.shape[1]
    hm = measure_hand(obs, camera_matrix(camera, w), hand, dist=np.asarray(camera.distortion, float),
                      name=opts.name)
    prof = hm.profile.model_copy(update={"description": f"set up by glovedrv setup: measured from {len(obs)} "
                                                        f"frames of {opts.source}"})
    for f in FINGERS:
        m = hm.fingers[f]
        lens = getattr(prof.fingers, f).lengths_mm.model_dump()
        say(f"  {f:<6} {m.method:<13} length {m.length_mm:6.1f} mm -> "
            + ", ".join(f"{k} {v:.1f}" for k, v in lens.items()) + f"  ({m.frames} frames)")
    for wmsg in hm.warnings:
        say(f"  warning: {wmsg}")
    say(f"hand: measured; hand length {hm.hand_length_mm:.1f} mm, breadth {hm.hand_breadth_mm:.1f} mm")
    return prof, hm.warnings


def tables_available() -> bool:
    try:
        from glovedrv.estimation.tablegen import build_table_set  # noqa: F401
        from glovedrv.estimation.tables import save_tables  # noqa: F401
    except ImportError:
        return False
    return True


def step_tables(opts: SetupOptions, hand: HandProfile, camera: CameraProfile, store: ProfileStore,
                say: Say) -> tuple[HandProfile, Path | None]:
    if not opts.tables:
        say("tables: skipped (--no-tables); the daemon will look for tables/<name>/ or run without")
        return hand, None
    if not tables_available():
        say("tables: the table generator (glovedrv.estimation.tablegen) is not available in this checkout; "
            "skipped -- run `glovedrv tables build` later")
        return hand, None
    from glovedrv.estimation.tablegen import GenerationSettings, build_table_set
    from glovedrv.estimation.tables import save_tables

    gs = GenerationSettings(seed=opts.seed, **({"poses": int(opts.table_poses)} if opts.table_poses else {}))
    t0 = time.perf_counter()
    say(f"tables: rendering {gs.poses} poses of {hand.name!r} (a few minutes at the default size; "
        "--table-poses N for a quick, coarser set)")
    try:
        with progress_bar(gs.poses, "tables") as bar:
            ts, rep, _ = build_table_set(hand, camera, gs, workers=opts.workers, progress=bar.update)
    except ValueError as e:
        raise TableError(f"tables for {hand.name}: {e} (raise --table-poses)") from None
    dest = save_tables(ts, store.table_dir(opts.name))
    say(f"tables: {rep.valid} of {rep.poses} poses rendered into {dest} ({time.perf_counter() - t0:.1f} s, "
        f"{rep.workers} workers)")
    rel = Path("..") / "tables" / opts.name  # relative to the profile file in <store>/hands/
    return hand.model_copy(update={"tables": rel.as_posix()}), dest


def run_setup(opts: SetupOptions, *, store: ProfileStore | None = None, say: Say | None = None) -> SetupResult:
    """Run every step; returns what was saved. Errors are GlovedrvErrors naming the step and what to do."""
    store = store or ProfileStore()
    say = say or (lambda s: log.info("%s", s))
    check_name(opts.name)
    if opts.hand not in ("right", "left"):
        raise UsageError(f"--hand {opts.hand!r}: use right or left")
    if (opts.hand_length_mm is None) != (opts.hand_breadth_mm is None):
        raise UsageError("give both --hand-length MM and --hand-breadth MM (or --measure-hand)")
    if opts.measure_hand and opts.hand_length_mm is not None:
        raise UsageError("--measure-hand and --hand-length/--hand-breadth exclude each other")
    if store.user_path(opts.name, "hand").exists() and not opts.force:
        raise UsageError(f"a hand profile {opts.name!r} already exists in {store.root} (use --force to replace it)")
    notes: list[str] = []
    camera, camera_sel = step_camera(opts, store, say)
    hand = _starting_profile(opts, store)
    if opts.preview is not None:
        from glovedrv.preview.setup_view import camera_steps

        hand = camera_steps(opts, hand, camera, say)
    frames = markers = None
    if opts.learn_colors or opts.measure_hand:
        frames = capture_hand_frames(opts, hand, camera, store, say)
        markers = detect_markers(frames, hand, camera)
    if opts.learn_colors and frames is not None and markers is not None:
        hand, w = step_colors(frames, markers, hand, camera, say)
        notes += w
    hand, w = step_hand(opts, frames, markers, hand, camera, say)
    notes += w
    hand = hand.model_copy(update={"name": opts.name, "tables": None})
    calib = None
    if opts.calibrate_hand:
        from glovedrv.setup.calibrate_steps import capture_calibration

        calib = capture_calibration(opts.source, shown_hand(opts, _starting_profile(opts, store), store), hand,
                                    camera, seed=opts.seed + 1, fps=opts.calibration_fps, say=say)
        from glovedrv.setup.calibrate_hand import phase_masks
        from glovedrv.setup.calibrate_size import step_hand_size

        open_mask, fist_mask = phase_masks([fr.timestamp_ns for fr in calib])
        hand, w = step_hand_size(calib, open_mask, hand, camera, say)
        notes += w
        from glovedrv.setup.calibrate_coupling import step_coupling

        hand, w = step_coupling(calib, open_mask, fist_mask, hand, camera, say)
        notes += w
    hand, tables_dir = step_tables(opts, hand, camera, store, say)
    if calib is not None:
        from glovedrv.setup.calibrate_steps import rebuild_priors, step_curl_range

        rebuild_priors(hand, camera, say)
        hand, w = step_curl_range(calib, hand, camera, tables_dir, say)
        notes += w
    path = store.save(hand, force=opts.force)
    say(f"saved hand profile {opts.name!r}: {path}")
    if opts.make_current:
        store.use(hand=opts.name, camera=camera_sel)
        say(f"current: hand {opts.name}, camera {camera_sel}")
    return SetupResult(hand, camera, path, tables_dir, notes)
