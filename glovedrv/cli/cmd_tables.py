"""``glovedrv tables build|plot|show``: table sets for hidden-finger estimation (docs/tables.md).

    glovedrv tables build --profile P [--out DIR] [--workers N] [--seed S] [--poses N]
    glovedrv tables plot [--profile P | DIR] --out DIR [--reference THESIS.yaml]
    glovedrv tables show [--profile P | DIR]

``build`` renders poses of the hand model along the grasp synergies and bins their
silhouette features into tables (default destination: the user store's
``tables/<profile name>/``, where the estimator finds them). ``plot`` draws heat maps
(PNG) and, when the thesis tables are found, side-by-side comparisons.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from glovedrv.errors import TableError, UsageError


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("tables", help="build, plot or show the hidden-finger tables of a hand profile",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="tables_command", metavar="ACTION")
    p.set_defaults(func=lambda a: _no_action(p))

    b = sub.add_parser("build", help="generate a table set by rendering the hand model")
    b.add_argument("--profile", default="default_right", help="hand profile name or file (default: default_right)")
    b.add_argument("--camera", default="webcam_640x480",
                   help="camera profile to render through (tables are metric: any camera can use them)")
    b.add_argument("--out", metavar="DIR", help="destination directory (default: the store's tables/<profile>/)")
    b.add_argument("--workers", type=int, default=None, metavar="N", help="processes (default: all cores)")
    b.add_argument("--seed", type=int, default=0, help="seed of the pose sampler (default 0; same seed = same set)")
    b.add_argument("--poses", type=int, default=None, metavar="N", help="poses to render (default 200000)")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(func=_build)

    pl = sub.add_parser("plot", help="draw the tables as heat maps (PNG), beside the thesis's where axes allow")
    pl.add_argument("source", nargs="?", metavar="DIR", help="a table-set directory (or give --profile)")
    pl.add_argument("--profile", help="plot this profile's table set (as the estimator would find it)")
    pl.add_argument("--out", required=True, metavar="DIR", help="directory for the PNG files")
    pl.add_argument("--reference", metavar="FILE",
                    help="the thesis tables to compare with (default: the copy shipped with glovedrv)")
    pl.set_defaults(func=_plot)

    sh = sub.add_parser("show", help="validate a table set and print its metadata")
    sh.add_argument("source", nargs="?", metavar="DIR")
    sh.add_argument("--profile", help="show this profile's table set")
    sh.set_defaults(func=_show)


def _no_action(p: argparse.ArgumentParser) -> int:
    p.print_help(sys.stderr)
    return 2


def _load_profile(name: str) -> Any:
    from glovedrv.profile.io import load_hand_profile

    return load_hand_profile(name)


def _build(args: argparse.Namespace) -> int:
    from glovedrv.estimation.tablegen import GenerationSettings, build_table_set
    from glovedrv.estimation.tables import save_tables
    from glovedrv.profile.io import load_camera_profile
    from glovedrv.profile.store import ProfileStore

    if args.poses is not None and args.poses < 1000:
        raise UsageError(f"--poses {args.poses}: use at least 1000 poses (tables need samples in every key)")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be at least 1")
    prof = _load_profile(args.profile)
    cam = load_camera_profile(args.camera)
    settings = GenerationSettings(seed=args.seed, **({"poses": args.poses} if args.poses else {}))
    out = Path(args.out) if args.out else ProfileStore().table_dir(prof.name)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=settings.poses, unit="pose", desc=f"tables {prof.name}", disable=None, file=sys.stderr)
    t0 = time.perf_counter()
    try:
        ts, rep, _ = build_table_set(prof, cam, settings, workers=args.workers,
                                     progress=bar.update if bar is not None else None)
    except ValueError as e:
        raise TableError(f"{prof.name}: {e}") from None
    finally:
        if bar is not None:
            bar.close()
    save_tables(ts, out)
    secs = time.perf_counter() - t0
    kinds = ", ".join(f"{k}: {s.shape[0]} tables of {s.shape[1]}x{s.shape[2]} ({100 * s.sampled_fraction():.0f}% "
                      "cells sampled)" for k, s in ts.stacks.items())
    print(f"built {out} for {prof.name}: {rep.poses} poses ({rep.valid} with a silhouette) in {secs:.1f} s "
          f"on {rep.workers} worker(s); {kinds}")
    return 0


def _resolve_set(args: argparse.Namespace) -> Any:
    from glovedrv.estimation.tables import find_tables, load_tables

    if args.source and args.profile:
        raise UsageError("give a table-set DIR or --profile, not both")
    if args.source:
        return load_tables(args.source)
    prof = _load_profile(args.profile or "default_right")
    ts = find_tables(prof)
    if ts is None:
        raise TableError(f"{prof.name}: no table set found (build one: glovedrv tables build --profile {prof.name})")
    return ts


def _plot(args: argparse.Namespace) -> int:
    from glovedrv.estimation.plot import plot_comparison, plot_set
    from glovedrv.estimation.reference import load_reference

    ts = _resolve_set(args)
    files = plot_set(ts, args.out)
    try:
        ref = load_reference(args.reference)
    except TableError as e:
        if args.reference:
            raise
        print(f"thesis tables not found ({e}); plotted the table set only", file=sys.stderr)
    else:
        files += plot_set(ref, args.out, prefix="thesis_")
        files += plot_comparison(ts, ref, args.out)
    for f in files:
        print(f)
    return 0


def _show(args: argparse.Namespace) -> int:
    ts = _resolve_set(args)
    m = ts.meta
    print(f"{ts.path}: {m.format} v{m.format_version}, profile {m.hand_profile} ({m.hand}), "
          f"normalisation {m.normalisation} (area {m.units.area}, perimeter {m.units.perimeter})")
    for kind, st in ts.stacks.items():
        axes = " x ".join(f"{a}[{len(g)}: {g[0]:g}..{g[-1]:g}]" for a, g in zip(st.key_axes, st.key_grid, strict=True))
        print(f"  {kind}: {st.shape[0]} tables of {st.shape[1]}x{st.shape[2]} cells over {axes}; "
              f"{100 * st.sampled_fraction():.0f}% of cells sampled")
    g = m.generated
    if g:
        print(f"  generated: {g.get('method')}, {g.get('poses')} poses, seed {g.get('seed')}, "
              f"{g.get('seconds')} s, {g.get('code_version')}, {g.get('created_utc')}")
    return 0
