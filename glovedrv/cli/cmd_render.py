"""``glovedrv render``: synthetic frames with ground truth (docs/renderer.md).

One frame::

    glovedrv render --pose POSE.yaml --out FRAME.png --truth TRUTH.json

writes FRAME.png, its silhouette FRAME.mask.png and the truth JSON. A motion::

    glovedrv render --motion open_to_fist --out DIR

writes DIR/000000.png, DIR/000000.mask.png, ... and DIR/truth.jsonl (one truth
object per frame, in order).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

import cv2

from glovedrv.errors import UsageError

log = logging.getLogger(__name__)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "render",
        help="render synthetic frames (and their ground truth) of a pose or a motion",
        description="Render the hand model through the synthetic camera: one pose to a frame, "
                    "its silhouette mask and a truth JSON, or a keyframed motion to a folder of frames "
                    "plus truth.jsonl. See docs/renderer.md.",
    )
    p.add_argument("--profile", default="default_right", help="hand profile name or path (default: default_right)")
    p.add_argument("--camera", default="webcam_640x480", help="camera profile name or path (default: webcam_640x480)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--pose", metavar="POSE.yaml", help="a pose file (docs/conventions.md)")
    src.add_argument("--motion", metavar="MOTION", help="a built-in or stored motion name, or MOTION.yaml")
    p.add_argument("--out", required=True, metavar="PATH",
                   help="--pose: the frame's image file (.png, .jpg); --motion: the output directory")
    p.add_argument("--truth", metavar="TRUTH.json", help="--pose: write the ground truth JSON here")
    p.add_argument("--no-mask", action="store_true", help="do not write the silhouette masks (*.mask.png)")
    p.add_argument("--frames", type=int, metavar="N", help="--motion: render at most N frames")
    p.add_argument("--fps", type=float, help="--motion: sample the motion at this rate instead of its own fps")
    p.add_argument("--seed", type=int, default=0, help="seed for the textured background and the noise (default 0)")
    p.add_argument("--noise", type=float, default=0.0, metavar="SIGMA",
                   help="gaussian sensor noise, sigma in 8-bit levels (default 0)")
    p.add_argument("--blur", type=float, default=0.0, metavar="PX", help="gaussian blur sigma in pixels (default 0)")
    p.add_argument("--brightness", type=float, default=1.0, help="brightness gain (default 1.0)")
    p.add_argument("--scale", type=float, default=1.0, help="resolution factor against the camera profile (default 1)")
    p.add_argument("--background", choices=("plain", "texture"), default="plain",
                   help="plain wall or a cluttered seeded texture (default plain)")
    p.add_argument("--no-markers", action="store_true", help="do not draw the fingertip colour markers")
    p.add_argument("--no-aruco", action="store_true", help="do not draw the back-of-hand ArUco marker")
    p.add_argument("--sleeve", action="store_true", help="draw a dark sleeve over the forearm")
    p.set_defaults(func=run)


def _options(args: argparse.Namespace) -> Any:
    from glovedrv.render import RenderOptions

    try:
        return RenderOptions(seed=args.seed, noise_sigma=args.noise, blur_px=args.blur, brightness=args.brightness,
                             background=args.background, scale=args.scale, markers=not args.no_markers,
                             aruco=not args.no_aruco, sleeve=args.sleeve)
    except ValueError as e:
        raise UsageError(f"bad render option: {e}") from None


def _write_image(path: Path, img: Any) -> None:
    if not cv2.haveImageWriter(str(path)):
        raise UsageError(f"{path}: OpenCV cannot write this image type (use .png or .jpg)")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"{path.parent}: cannot create the directory ({e.strerror})") from None
    if not cv2.imwrite(str(path), img):
        raise UsageError(f"{path}: cannot write the image (check the directory and permissions)")


def mask_path(frame_path: Path) -> Path:
    """FRAME.png -> FRAME.mask.png (always PNG: masks must stay exact)."""
    return frame_path.with_name(frame_path.stem + ".mask.png")


def run(args: argparse.Namespace) -> int:
    from glovedrv.profile.io import load_camera_profile, load_hand_profile
    from glovedrv.render import SyntheticCamera

    opts = _options(args)
    hand = load_hand_profile(args.profile)
    camera = load_camera_profile(args.camera)
    if args.pose is not None:
        return _render_pose(args, SyntheticCamera(hand, camera, opts))
    return _render_motion(args, SyntheticCamera(hand, camera, opts), hand)


def _render_pose(args: argparse.Namespace, cam: Any) -> int:
    from glovedrv.pose import load_pose
    from glovedrv.profile.io import atomic_write_text

    if args.frames is not None or args.fps is not None:
        raise UsageError("--frames and --fps apply to --motion only")
    pose = load_pose(args.pose)
    out = Path(args.out)
    if out.is_dir():
        raise UsageError(f"{out}: is a directory; --out takes the frame's file name with --pose")
    res = cam.render(pose, 0)
    res.truth["frame"] = out.name
    _write_image(out, res.image)
    if not args.no_mask:
        _write_image(mask_path(out), res.mask)
    if args.truth:
        try:
            atomic_write_text(args.truth, json.dumps(res.truth, indent=1) + "\n")
        except OSError as e:
            raise UsageError(f"{args.truth}: cannot write the truth file ({e.strerror})") from None
    vis = ", ".join(f"{f} {v:.2f}" for f, v in res.truth["tip_visible_fraction"].items())
    print(f"wrote {out} ({res.image.shape[1]}x{res.image.shape[0]}); tips visible: {vis}")
    return 0


def _render_motion(args: argparse.Namespace, cam: Any, hand: Any) -> int:
    from tqdm import tqdm

    from glovedrv.render.motion import load_motion

    if args.truth:
        raise UsageError("--truth applies to --pose; a motion's truth goes to OUT/truth.jsonl")
    motion = load_motion(args.motion, hand)
    fps = motion.fps if args.fps is None else args.fps
    if not fps > 0 or fps > 1000:
        raise UsageError(f"--fps must be in (0, 1000], got {fps}")
    n = int(motion.duration_s * fps + 1e-9) + 1
    if args.frames is not None:
        if args.frames < 1:
            raise UsageError(f"--frames must be >= 1, got {args.frames}")
        n = min(n, args.frames)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is not a directory; --out takes a directory with --motion")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fh = open(out / "truth.jsonl", "w", encoding="utf-8")  # noqa: SIM115 - closed below
    except OSError as e:
        raise UsageError(f"{out}: cannot write there ({e.strerror})") from None
    with fh, tqdm(total=n, desc=f"render {motion.name}", unit="frame", disable=None, file=sys.stderr) as bar:
        for seq in range(n):
            t = seq / fps
            res = cam.render(motion.pose_at(t), seq)
            name = f"{seq:06d}.png"
            res.truth["frame"] = name
            res.truth["t_motion_s"] = t
            _write_image(out / name, res.image)
            if not args.no_mask:
                _write_image(mask_path(out / name), res.mask)
            fh.write(json.dumps(res.truth) + "\n")
            bar.update(1)
    print(f"wrote {n} frames of {motion.name!r} to {out} (truth in {out / 'truth.jsonl'})")
    return 0
