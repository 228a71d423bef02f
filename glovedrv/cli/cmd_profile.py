"""``glovedrv profile ...``: the per-user profile store, and the camera-calibration step of setup.

Actions: create, list, show, use, delete, export, import, validate (the store, glovedrv.profile.store);
board, calibrate (glovedrv.setup.calibration). See docs/profiles.md.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from glovedrv.errors import UsageError
from glovedrv.profile import io as pio
from glovedrv.profile.migrate import version_of
from glovedrv.profile.models import SCHEMA_VERSION, HandProfile
from glovedrv.profile.scale import anthropometric_profile, scaled
from glovedrv.profile.store import KINDS, ProfileStore, check_name, load_profile_file, looks_like_path, mirrored

if TYPE_CHECKING:
    from glovedrv.setup.calibration import BoardSpec

DESCRIPTION = """\
Hand and camera profiles: your own in the store ($GLOVEDRV_HOME, else $XDG_CONFIG_HOME/glovedrv),
the built-ins shipped in the package. Names are looked up in the store first. Actions taking a name also take
--kind hand|camera; without it a hand profile of that name is preferred, then a camera profile;
a file's own `kind:` key decides for paths. Reference: docs/profiles.md."""

HAND_LENGTH_RANGE_MM = (80.0, 300.0)  # wrist crease to middle fingertip: a small child to past the largest adult
HAND_BREADTH_RANGE_MM = (40.0, 150.0)


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser("profile", help="manage hand and camera profiles (the per-user store)",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="profile_command", metavar="ACTION")
    p.set_defaults(func=lambda a: _no_action(p))

    def kind_opt(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--kind", choices=KINDS, default=None,
                        help="hand or camera profile (default: a hand profile of that name, else a camera one; "
                             "for files: the file's own kind key)")

    c = sub.add_parser("create", help="make a hand profile by scaling the default hand to your hand's size")
    c.add_argument("name", metavar="NAME")
    c.add_argument("--hand-length", type=float, metavar="MM",
                   help="wrist crease to the tip of the middle finger, mm (required unless --from)")
    c.add_argument("--hand-breadth", type=float, metavar="MM",
                   help="across the knuckles (metacarpal heads), without the thumb, mm (required unless --from)")
    c.add_argument("--hand", choices=("right", "left"), default=None,
                   help="which hand (default: right, or the --from profile's hand)")
    c.add_argument("--from", dest="from_profile", metavar="PROFILE",
                   help="scale this hand profile (name or file) instead of the anthropometric default; "
                        "keeps its ranges, synergies and markers")
    c.add_argument("--description", default="", help="free text stored in the profile")
    c.add_argument("--force", action="store_true", help="replace an existing profile of that name")
    c.set_defaults(func=_create)

    ls = sub.add_parser("list", help="list user and built-in profiles; * marks the current ones")
    ls.add_argument("--kind", choices=KINDS, default=None, help="only this kind")
    ls.set_defaults(func=_list)

    sh = sub.add_parser("show", help="print a profile as YAML (validated, defaults filled in)")
    sh.add_argument("name", metavar="NAME_OR_FILE")
    kind_opt(sh)
    sh.set_defaults(func=_show)

    u = sub.add_parser("use", help="select the current hand profile (and/or camera profile)")
    u.add_argument("name", metavar="NAME", nargs="?", help="hand profile to make current")
    u.add_argument("--camera", metavar="C", help="camera profile to make current")
    u.set_defaults(func=_use)

    d = sub.add_parser("delete", help="delete a user profile (built-ins cannot be deleted)")
    d.add_argument("name", metavar="NAME")
    kind_opt(d)
    d.add_argument("--force", action="store_true", help="delete it even if it is the current one")
    d.add_argument("--with-tables", action="store_true", help="also delete the hand profile's table set")
    d.set_defaults(func=_delete)

    e = sub.add_parser("export", help="write a validated copy of a profile to a file")
    e.add_argument("name", metavar="NAME")
    e.add_argument("file", metavar="FILE")
    kind_opt(e)
    e.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    e.set_defaults(func=_export)

    i = sub.add_parser("import", help="validate a profile file and copy it into the store")
    i.add_argument("file", metavar="FILE")
    i.add_argument("--name", metavar="N", help="store it under this name (default: the file's name key)")
    kind_opt(i)
    i.add_argument("--force", action="store_true", help="replace an existing profile of that name")
    i.set_defaults(func=_import)

    v = sub.add_parser("validate", help="check a profile file or name; exit 0 if valid, 2 with the reason if not")
    v.add_argument("target", metavar="FILE_OR_NAME")
    kind_opt(v)
    v.set_defaults(func=_validate)

    board_opts = add_board_options
    b = sub.add_parser("board", help="write the ChArUco calibration board as a PNG to print")
    b.add_argument("out", metavar="FILE.png")
    board_opts(b)
    b.add_argument("--dpi", type=float, default=300.0, help="print resolution (default 300; print at 100%%)")
    b.set_defaults(func=_board)

    cal = sub.add_parser("calibrate", help="make a camera profile from photos of the printed board")
    cal.add_argument("name", metavar="NAME", help="camera profile to create in the store")
    cal.add_argument("images", metavar="IMAGE_OR_DIR", nargs="+",
                     help="board photos (png/jpg) or directories of them, all from the camera at one resolution")
    board_opts(cal)
    cal.add_argument("--min-views", type=int, default=5, help="usable views required (default 5)")
    cal.add_argument("--fps", type=float, default=30.0, help="the camera's frame rate to store (default 30)")
    cal.add_argument("--device", default=None, help="device index or path to store as the default source")
    cal.add_argument("--use", action="store_true", help="also make it the current camera profile")
    cal.add_argument("--force", action="store_true", help="replace an existing profile of that name")
    cal.set_defaults(func=_calibrate)


def _no_action(p: argparse.ArgumentParser) -> int:
    p.print_help(sys.stderr)
    return 2


def _check_size(value: float | None, flag: str, bounds: tuple[float, float]) -> None:
    if value is None:
        return
    lo, hi = bounds
    if not (lo <= value <= hi):
        raise UsageError(f"{flag} {value:g}: expected millimetres between {lo:g} and {hi:g}")


def _create(args: argparse.Namespace) -> int:
    store = ProfileStore()
    name = check_name(args.name)
    _check_size(args.hand_length, "--hand-length", HAND_LENGTH_RANGE_MM)
    _check_size(args.hand_breadth, "--hand-breadth", HAND_BREADTH_RANGE_MM)
    if args.from_profile:
        src = store.load(args.from_profile, "hand")
        assert isinstance(src, HandProfile)
        length = args.hand_length or src.anthropometry.hand_length_mm
        breadth = args.hand_breadth or src.anthropometry.hand_breadth_mm
        prof = scaled(src, length, breadth, name=name)
        prof = mirrored(prof, args.hand or prof.hand)
        desc = args.description or (f"{prof.hand} hand scaled from {src.name!r} to length {length:g} mm, "
                                    f"breadth {breadth:g} mm")
        prof = prof.model_copy(update={"description": desc, "tables": None})
    else:
        if args.hand_length is None or args.hand_breadth is None:
            raise UsageError("profile create: give --hand-length MM and --hand-breadth MM (or --from PROFILE)")
        prof = anthropometric_profile(args.hand_length, args.hand_breadth, hand=args.hand or "right",
                                      name=name, description=args.description)
    path = store.save(prof, force=args.force)
    print(f"created {prof.hand} hand profile {name!r}: {path}")
    return 0


def _list(args: argparse.Namespace) -> int:
    store = ProfileStore()
    sel = store.current()
    print(f"store: {store.root}")
    for kind in (args.kind,) if args.kind else KINDS:
        entries = store.entries(kind)
        print(f"{kind} profiles (current: {getattr(sel, kind)}):")
        if not entries:
            print("  (none)")
        width = max((len(e.name) for e in entries), default=0)
        for e in entries:
            mark = "*" if e.current else " "
            note = "built-in" if e.origin == "builtin" else "user"
            if e.shadowed:
                note += ", hidden by the user profile"
            print(f"  {mark} {e.name:<{width}}  {note:<10}  {e.path}")
    if not args.kind:
        sets = store.table_sets()
        print("table sets:" + ("" if sets else " (none)"))
        for s in sets:
            print(f"    {s}  {store.table_dir(s)}")
    return 0


def _show(args: argparse.Namespace) -> int:
    prof = ProfileStore().load(args.name, args.kind)
    sys.stdout.write(pio.dump_yaml(pio.profile_to_dict(prof)))
    return 0


def _use(args: argparse.Namespace) -> int:
    if args.name is None and args.camera is None:
        raise UsageError("profile use: give a hand profile NAME and/or --camera NAME")
    sel = ProfileStore().use(hand=args.name, camera=args.camera)
    print(f"current: hand {sel.hand}, camera {sel.camera}")
    return 0


def _delete(args: argparse.Namespace) -> int:
    store = ProfileStore()
    path = store.delete(args.name, args.kind, force=args.force)
    print(f"deleted {path}")
    if args.with_tables and store.remove_table_set(args.name):
        print(f"deleted table set {store.table_dir(args.name)}")
    return 0


def _export(args: argparse.Namespace) -> int:
    path = ProfileStore().export(args.name, args.file, kind=args.kind, force=args.force)
    print(f"exported {args.name!r} to {path}")
    return 0


def _import(args: argparse.Namespace) -> int:
    path = ProfileStore().import_file(args.file, kind=args.kind, name=args.name, force=args.force)
    print(f"imported {args.file} as {path.stem!r}: {path}")
    return 0


def _validate(args: argparse.Namespace) -> int:
    target = args.target
    if looks_like_path(target):
        path, kind = target, args.kind
    else:
        entry = ProfileStore().find(target, args.kind)
        path, kind = str(entry.path), entry.kind
    prof = load_profile_file(path, kind)  # raises the one-line ProfileError
    data = pio.read_yaml(path)
    original = version_of(data, path=path) if isinstance(data, dict) else SCHEMA_VERSION
    note = f" (schema_version {original}, upgraded in memory to {SCHEMA_VERSION})" if original != SCHEMA_VERSION else ""
    print(f"{path}: valid {prof.kind} profile {prof.name!r}{note}")
    return 0


def add_board_options(sp: argparse.ArgumentParser) -> None:
    """The ChArUco board's options (``profile board``, ``profile calibrate``, ``print board``)."""
    sp.add_argument("--board", default="7x5", metavar="COLSxROWS", help="chessboard squares (default 7x5)")
    sp.add_argument("--square-mm", type=float, default=30.0, help="square side as printed, mm (default 30)")
    sp.add_argument("--marker-mm", type=float, default=22.0, help="ArUco marker side, mm (default 22)")
    sp.add_argument("--dictionary", default="DICT_5X5_50",
                    help="ArUco dictionary (default DICT_5X5_50: not the hand marker's, so neither is taken "
                         "for the other)")


def board_spec(args: argparse.Namespace) -> BoardSpec:  # imported lazily: cv2 is slow to import
    from glovedrv.setup.calibration import BoardSpec

    try:
        cols, rows = (int(x) for x in args.board.lower().split("x"))
    except ValueError:
        raise UsageError(f"--board {args.board!r}: expected COLSxROWS, e.g. 7x5") from None
    return BoardSpec(cols, rows, args.square_mm, args.marker_mm, args.dictionary)


def _board(args: argparse.Namespace) -> int:
    from glovedrv.setup.calibration import write_board_png

    spec = board_spec(args)
    path = write_board_png(args.out, spec, dpi=args.dpi)
    w, h = spec.size_mm
    print(f"wrote {path}: {spec.squares_x}x{spec.squares_y} board, {w:g} x {h:g} mm; print at 100% scale and "
          f"check that a square measures {spec.square_mm:g} mm (else pass --square-mm with what you measure)")
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from glovedrv.setup.calibration import calibrate, detect_board, load_images

    spec = board_spec(args)
    name = check_name(args.name)
    views = []
    for path, img in load_images(args.images):
        v = detect_board(img, spec, name=path)
        if v is None:
            print(f"  {path}: board not found (or too few corners)", file=sys.stderr)
        else:
            views.append(v)
    cal = calibrate(views, spec, min_views=args.min_views)
    device: str | int | None = args.device
    if isinstance(device, str) and device.isdigit():
        device = int(device)
    prof = cal.camera_profile(name, fps=args.fps, device=device)
    path = ProfileStore().save(prof, force=args.force)
    print(f"created camera profile {name!r}: {path}")
    print(f"  {cal.views_used} views, RMS reprojection error {cal.rms_px:.3f} px; fx {cal.fx:.2f} fy {cal.fy:.2f} "
          f"cx {prof.intrinsics.cx:.2f} cy {prof.intrinsics.cy:.2f}")
    if cal.rms_px > 1.0:
        print("  warning: RMS error over 1 px: check the square size, focus and lighting, and retake blurred views",
              file=sys.stderr)
    if args.use:
        ProfileStore().use(camera=name)
        print("  now the current camera profile")
    return 0
