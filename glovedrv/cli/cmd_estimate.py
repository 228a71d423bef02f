"""``glovedrv estimate``: estimate from stored frames with the same pipeline as ``run``.

One JSON object per frame on stdout (``--json``), in order: the estimate of
docs/conventions.md plus ``frame`` (the file name). ``--overlay DIR`` writes the
front end's debug overlay per frame.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from glovedrv.capture.images import IMAGE_SUFFIXES, list_images, read_image
from glovedrv.errors import CaptureError, UsageError

if TYPE_CHECKING:
    from concurrent.futures import Future

    import numpy as np

log = logging.getLogger(__name__)


def register(sub: Any) -> None:
    p = sub.add_parser(
        "estimate", help="estimate joint angles from stored frames (same pipeline as run)",
        description="Estimate all 20 joint angles from image files or folders of images, in order "
                    "(folders sorted by name), with the same pipeline as `glovedrv run`.",
    )
    p.add_argument("inputs", nargs="+", metavar="FRAME_OR_DIR", help="image files and/or folders of images")
    p.add_argument("--profile", help="hand profile name or file (default: the current one, else default_right)")
    p.add_argument("--camera", help="camera profile name or file (default: the current one, else webcam_640x480)")
    p.add_argument("--json", action="store_true", help="one JSON object per frame on stdout (the default output)")
    p.add_argument("--overlay", metavar="DIR", help="write a debug overlay image per frame into DIR")
    p.add_argument("--fps", type=float, help="frame rate the frames were taken at (default: the camera profile's)")
    p.add_argument("--policy", metavar="NAME",
                   help="combiner policy by name: best, thesis (the thesis-faithful combination), tables (per "
                        "frame only), or one a plugin registers (default: the hand profile's policy, else best)")
    p.add_argument("--tables", metavar="DIR", help="table set to use (default: the profile's)")
    p.add_argument("--no-filter", action="store_true", help="do not smooth the output (One Euro filter off)")
    p.add_argument("--independent", action="store_true",
                   help="the frames are unrelated stills: estimate each on its own (no history, no filter). "
                        "Without it, jumps between frames are detected and restart the temporal state "
                        "(docs/temporal.md, cuts)")
    p.add_argument("--online-size", action=argparse.BooleanOptionalAction, default=None,
                   help="learn the hand's size against the profile from frames with visible fingertips "
                        "(default: on, except under the thesis policy; docs/setup.md)")
    p.add_argument("--plugins-dir", metavar="DIR", help="load loose *.py plugins from DIR")
    p.set_defaults(func=run)


def expand_inputs(inputs: list[str]) -> list[Path]:
    """Files as given; folders -> their images sorted by name. Errors name the path."""
    out: list[Path] = []
    for s in inputs:
        p = Path(s)
        if p.is_dir():
            files = list_images(p)
            if not files:
                raise CaptureError(f"{p}: no image files ({', '.join(IMAGE_SUFFIXES)}) in this folder")
            out.extend(files)
        elif p.is_file():
            out.append(p)
        else:
            raise CaptureError(f"{p}: no such file or folder")
    return out


PREFETCH_FRAMES = 3  # frames decoded ahead of the one being estimated


def prefetched(files: list[Path], size: tuple[int, int]) -> Iterator[Future[np.ndarray]]:
    """One future per file, in order, of ``read_image(file, size)``, decoded ahead on a worker thread (OpenCV
    decodes without holding the GIL, so the next frames' decoding overlaps this frame's estimate): its
    ``result()`` is the image or raises the file's CaptureError. At most :data:`PREFETCH_FRAMES` frames
    are decoded ahead of the one taken."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="glovedrv-decode") as pool:
        pending: deque[Future[np.ndarray]] = deque()
        todo = iter(files)
        try:
            while True:
                while len(pending) <= PREFETCH_FRAMES:
                    path = next(todo, None)
                    if path is None:
                        break
                    pending.append(pool.submit(read_image, path, size))
                if not pending:
                    return
                yield pending.popleft()
        finally:
            for f in pending:
                f.cancel()


def _posture_model_with_progress(hand: Any, cam: Any) -> None:
    """A first-time posture-model build for this hand (~30 s) shows a progress bar instead of looking hung;
    the pipeline's warm-up then finds the model in memory."""
    from glovedrv.temporal.posture_model import LIBRARY_SIZE, is_cached, posture_model_for

    if is_cached(hand):
        return
    from tqdm import tqdm

    print(f"building the posture model for {hand.name} once (cached for later runs)", file=sys.stderr)
    with tqdm(total=LIBRARY_SIZE, unit="posture", desc=f"posture model {hand.name}", disable=None,
              file=sys.stderr) as bar:
        try:
            posture_model_for(hand, cam, progress=bar.update)
        except Exception as e:  # noqa: BLE001 - the pipeline's warm-up reports it and the fallback answers
            log.debug("posture model build failed here: %s", e)


def run(args: argparse.Namespace) -> int:
    import cv2

    from glovedrv.cli.cmd_run import default_profile_names, load_profiles
    from glovedrv.hookspecs import ComponentContext
    from glovedrv.pipeline import build_pipeline
    from glovedrv.plugins import collect, get_plugin_manager
    from glovedrv.settings import Settings
    from glovedrv.types import Frame

    if args.fps is not None and args.fps <= 0:
        raise UsageError(f"--fps must be > 0 (got {args.fps})")
    files = expand_inputs(args.inputs)
    dp, dc = default_profile_names()
    hand, cam = load_profiles(args.profile or dp, args.camera or dc)
    # one image: refused (exit 2) before the estimator is built when it is not a readable frame of this camera
    single = read_image(files[0], (cam.width, cam.height)) if len(files) == 1 else None
    settings = Settings(policy=args.policy, tables=args.tables, filter=False if args.no_filter else None,
                        independent=bool(args.independent), online_size=args.online_size)
    ctx = ComponentContext(hand, cam, settings)
    registry = collect(get_plugin_manager(plugins_dir=args.plugins_dir))
    pipeline = build_pipeline(ctx, registry)
    if "posture" in pipeline.strategies:
        _posture_model_with_progress(hand, cam)
    pipeline.warm_up()  # stored frames: every strategy ready before the first one, so output is repeatable
    overlay_dir = Path(args.overlay) if args.overlay else None
    if overlay_dir is not None:
        overlay_dir.mkdir(parents=True, exist_ok=True)
        from glovedrv.features.overlay import draw_overlay
    fps = args.fps or cam.fps
    skipped = 0
    out = sys.stdout
    if single is not None:
        from concurrent.futures import Future

        done: Future[np.ndarray] = Future()
        done.set_result(single)
        decoded: Iterator[Future[np.ndarray]] = iter([done])
    else:
        decoded = prefetched(files, (cam.width, cam.height))
    try:
        for seq, path in enumerate(files):
            try:  # header checked before decoding; the wrong size is refused, never estimated
                image = next(decoded).result()
            except CaptureError as e:
                log.error("%s; skipped", e)
                skipped += 1
                continue
            frame = Frame(image=image, seq=seq, timestamp_ns=int(round(seq / fps * 1e9)), source="images",
                          name=path.name)
            # stored frames come one after the other, with no idle time between them for the work the daemon does
            # after a frame's datagrams are out (caches for the next frame): left out, the next frame does what it
            # needs itself, with the same answers (EstimationPipeline.after_frame)
            est = pipeline.process(frame, defer_after_frame=True)
            obj = est.to_json_dict()
            obj["frame"] = path.name
            out.write(json.dumps(obj, separators=(",", ":")) + "\n")
            if overlay_dir is not None:
                feats = pipeline.last_features  # the overlay shows what the front end saw for this frame
                if feats is not None:
                    cv2.imwrite(str(overlay_dir / f"{path.stem}.overlay.png"), draw_overlay(image, feats, cam))
        out.flush()
    finally:
        close = getattr(decoded, "close", None)
        if close is not None:
            close()
        pipeline.close()
    if skipped:
        log.warning("%d of %d frames were unreadable and skipped", skipped, len(files))
    return 2 if skipped == len(files) else 0
