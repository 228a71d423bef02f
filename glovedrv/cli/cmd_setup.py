"""``glovedrv setup NAME`` (also ``glovedrv profile setup NAME``): build a user's profile (docs/setup.md)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from glovedrv.cli.cmd_run import DEFAULT_PREVIEW_PORT, preview_port
from glovedrv.errors import UsageError

DESCRIPTION = """\
Build a hand profile NAME in your store, step by step: camera, marker colours, hand, tables; then
make it current. Every step runs from flags (scriptable); a question is asked only when stdin is a
terminal and the flag is missing (--yes: never ask, take the defaults). On the synthetic camera:

  glovedrv setup alice --source synthetic --measure-hand --yes
  glovedrv setup bob --source synthetic --synthetic-hand BOB.yaml --measure-hand --yes
  glovedrv run --profile alice

Reference: docs/setup.md."""

HAND_LENGTH_RANGE_MM = (80.0, 300.0)
HAND_BREADTH_RANGE_MM = (40.0, 150.0)


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", metavar="NAME", help="hand profile to create in the store")
    p.add_argument("--source", default="synthetic",
                   help="where frames come from: synthetic, camera:INDEX_OR_PATH, video:PATH, images:DIR "
                        "(default synthetic)")
    g = p.add_argument_group("1. camera")
    g.add_argument("--camera", metavar="C",
                   help="accept this camera profile (name or file; default: the current one, else webcam_640x480)")
    g.add_argument("--calibrate", action="store_true",
                   help="calibrate the camera from ChArUco board views (print it with `glovedrv print board`); "
                        "saves camera profile NAME-camera")
    g = p.add_argument_group("2. marker colours")
    g.add_argument("--skip-colors", action="store_true",
                   help="keep the colour ranges derived from the nominal marker colours")
    g.add_argument("--frames", type=int, default=36, metavar="N", help="frames of the open hand to capture (36)")
    g.add_argument("--preview", nargs="?", const=DEFAULT_PREVIEW_PORT, type=preview_port, metavar="PORT",
                   help=f"first show the camera at http://127.0.0.1:PORT/ (default {DEFAULT_PREVIEW_PORT}): "
                        "framing check, calibration board detections, and "
                        "picking each marker's colour by clicking it (docs/preview.md)")
    g = p.add_argument_group("3. hand")
    g.add_argument("--hand", choices=("right", "left"), default="right", help="which hand (default right)")
    g.add_argument("--from", dest="start_from", metavar="PROFILE",
                   help="starting hand profile (default default_<hand>): ranges, synergies, markers, split ratios")
    g.add_argument("--hand-length", type=float, metavar="MM", help="wrist crease to middle fingertip, mm")
    g.add_argument("--hand-breadth", type=float, metavar="MM", help="across the knuckles, without the thumb, mm")
    g.add_argument("--measure-hand", action="store_true",
                   help="measure finger lengths and MP joints from the camera (open hand, fingers sweeping)")
    g.add_argument("--synthetic-hand", metavar="PROFILE",
                   help="--source synthetic: the hand the synthetic camera shows (default: the starting profile)")
    g.add_argument("--no-calibrate-hand", action="store_true",
                   help="skip the calibration motion (open hand, spread, each finger bent, fist): the posture prior "
                        "rebuilt for your hand and each finger's 0..1 curl range")
    g.add_argument("--calibration-fps", type=float, default=None, metavar="FPS",
                   help="frame rate of the calibration capture (default: the camera's)")
    g = p.add_argument_group("4. tables")
    g.add_argument("--no-tables", action="store_true", help="do not generate the table set")
    g.add_argument("--table-poses", type=int, default=None, metavar="N",
                   help="poses rendered for the tables (default: the table generator's, the finest; a few "
                        "thousand give a quick, coarse set)")
    g.add_argument("--workers", type=int, default=None, metavar="N", help="table rendering processes (default: CPUs)")
    p.add_argument("--seed", type=int, default=0, help="seed of the synthetic frames and of table sampling")
    p.add_argument("--force", action="store_true", help="replace an existing profile NAME")
    p.add_argument("--no-use", action="store_true", help="do not make the new profile current")
    p.add_argument("--yes", "-y", action="store_true", help="never ask; take the defaults for what flags leave open")
    p.set_defaults(func=run)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("setup", help="build your profile: camera, marker colours, hand, tables",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_arguments(p)
    _attach_to_profile(subparsers)


def _attach_to_profile(subparsers: Any) -> None:
    """Also offer ``glovedrv profile setup NAME`` when the profile command is registered (before us).

    argparse has no public way to reach a parser's sub-command action, so this looks through
    ``_actions``; if that ever changes, only the alias disappears (``glovedrv setup`` stays).
    """
    prof = getattr(subparsers, "choices", {}).get("profile")
    if prof is None:
        return
    for action in getattr(prof, "_actions", []):
        if isinstance(action, argparse._SubParsersAction) and "setup" not in action.choices:
            sp = action.add_parser("setup", help="build your profile: camera, marker colours, hand, tables "
                                                 "(= glovedrv setup)",
                                   description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
            _add_arguments(sp)
            return


def _interactive(args: argparse.Namespace) -> bool:
    try:
        return not args.yes and sys.stdin.isatty()
    except (AttributeError, ValueError):
        return False


def _fill_by_questions(args: argparse.Namespace) -> None:
    """Ask for what no flag decided (terminal only)."""
    from glovedrv.setup.wizard import ask

    if args.camera is None and not args.calibrate:
        a = ask("Camera: calibrate it with the printed board now? (y/N)", "n")
        args.calibrate = a.lower().startswith("y")
    if args.hand_length is None and not args.measure_hand:
        a = ask("Hand: measure it from the camera (m), type its length and breadth (t), or keep the default (k)?",
                "m")
        if a.lower().startswith("m"):
            args.measure_hand = True
        elif a.lower().startswith("t"):
            args.hand_length = float(ask("  hand length, wrist crease to middle fingertip (mm):", "187"))
            args.hand_breadth = float(ask("  hand breadth across the knuckles (mm):", "84"))


def _check(value: float | None, flag: str, bounds: tuple[float, float]) -> None:
    if value is not None and not bounds[0] <= value <= bounds[1]:
        raise UsageError(f"{flag} {value:g}: expected millimetres between {bounds[0]:g} and {bounds[1]:g}")


def run(args: argparse.Namespace) -> int:
    from glovedrv.setup.wizard import SetupOptions, run_setup

    if _interactive(args):
        _fill_by_questions(args)
    _check(args.hand_length, "--hand-length", HAND_LENGTH_RANGE_MM)
    _check(args.hand_breadth, "--hand-breadth", HAND_BREADTH_RANGE_MM)
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be at least 1")
    if args.frames < 4:
        raise UsageError(f"--frames {args.frames}: need at least 4")
    if args.calibration_fps is not None and not 2.0 <= args.calibration_fps <= 240.0:
        raise UsageError(f"--calibration-fps {args.calibration_fps:g}: expected 2 to 240 frames per second")
    if args.table_poses is not None and args.table_poses < 1000:
        raise UsageError(f"--table-poses {args.table_poses}: need at least 1000")
    opts = SetupOptions(
        name=args.name, source=args.source, camera=args.camera, calibrate=args.calibrate, hand=args.hand,
        start_from=args.start_from, hand_length_mm=args.hand_length, hand_breadth_mm=args.hand_breadth,
        measure_hand=args.measure_hand, learn_colors=not args.skip_colors, frames=args.frames,
        tables=not args.no_tables, table_poses=args.table_poses, workers=args.workers,
        synthetic_hand=args.synthetic_hand, calibrate_hand=not args.no_calibrate_hand,
        calibration_fps=args.calibration_fps, seed=args.seed, force=args.force, make_current=not args.no_use,
        preview=args.preview,
    )
    res = run_setup(opts, say=print)
    demo = " --source synthetic" if args.source.startswith("synthetic") else ""  # run's default is a camera
    print(f"done: `glovedrv run --profile {res.profile.name}{demo}` (camera {res.camera.name})")
    return 0
