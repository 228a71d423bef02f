"""``glovedrv print marker|board --out FILE``: true-scale sheets to print (docs/markers.md)."""

from __future__ import annotations

import argparse
from typing import Any

from glovedrv.cli.cmd_profile import add_board_options, board_spec


def register(sub: Any) -> None:
    p = sub.add_parser("print", help="write the marker sheet or the calibration board as a true-scale PDF/PNG",
                       description="Writes a one-page PDF (or PNG, by the extension of --out) for A4 or US Letter "
                                   "at true scale: print it at 100 %% ('actual size') and check the ruler. "
                                   "Reference: docs/markers.md.")
    p.set_defaults(func=lambda a: _no_action(p))
    what = p.add_subparsers(dest="print_command", metavar="SHEET")

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--out", required=True, metavar="FILE", help="FILE.pdf or FILE.png")
        sp.add_argument("--paper", choices=("a4", "letter"), default="a4", help="paper size (default a4)")
        sp.add_argument("--dpi", type=float, default=300.0, help="resolution of the drawing (default 300)")

    m = what.add_parser("marker", help="the profile's back-of-hand ArUco marker, the fingertip colours, a ruler")
    common(m)
    m.add_argument("--profile", help="hand profile (default: the current one)")
    m.set_defaults(func=_marker)
    b = what.add_parser("board", help="the ChArUco camera-calibration board and a ruler (landscape)")
    common(b)
    add_board_options(b)
    b.set_defaults(func=_board)


def _no_action(p: argparse.ArgumentParser) -> int:
    p.print_help()
    return 2


def _marker(args: argparse.Namespace) -> int:
    from glovedrv.cli.cmd_run import default_profile_names
    from glovedrv.profile.io import load_hand_profile
    from glovedrv.setup.printsheet import marker_sheet, paper_mm, write_sheet

    hand = load_hand_profile(args.profile or default_profile_names()[0])
    path = write_sheet(marker_sheet(hand, args.paper, args.dpi), args.out, paper_mm(args.paper))
    a = hand.markers.aruco
    print(f"wrote {path}: {a.dictionary} id {a.id}, black square {a.side_mm:g} mm, on {args.paper}; print at 100 % "
          f"and check that the ruler's 0 to 10 measures 100 mm")
    return 0


def _board(args: argparse.Namespace) -> int:
    from glovedrv.setup.printsheet import board_sheet, paper_mm, write_sheet

    spec = board_spec(args)
    path = write_sheet(board_sheet(spec, args.paper, args.dpi), args.out, paper_mm(args.paper, landscape=True))
    print(f"wrote {path}: {spec.squares_x}x{spec.squares_y} ChArUco board, squares {spec.square_mm:g} mm, "
          f"{spec.dictionary}, on {args.paper} (landscape); print at 100 % and check the ruler")
    return 0
