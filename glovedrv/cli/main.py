"""``glovedrv`` entry point: argparse subcommands, one module each.

Each module in :data:`COMMANDS` defines ``register(subparsers)``, which adds its
parser and sets ``func`` to a callable taking the parsed namespace and
returning an exit status. Errors derived from GlovedrvError print one line on
stderr and exit 2; anything else prints one line and exits 1 (``--debug`` for
the traceback).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence
from typing import NoReturn

import glovedrv
from glovedrv.errors import GlovedrvError, clip

COMMANDS: tuple[str, ...] = (
    "run",
    "preview",
    "render",
    "estimate",
    "tables",
    "bench",
    "listen",
    "status",
    "plugins",
    "profile",
    "setup",
    "service",
    "cameras",
    "print",
)

# commands whose module adds to another command's parser: loaded with it (cmd_setup adds ``profile setup``)
EXTENDED_BY: dict[str, tuple[str, ...]] = {"profile": ("setup",)}

log = logging.getLogger("glovedrv")


def command_modules(argv: Sequence[str]) -> tuple[str, ...]:
    """The command modules to load for ``argv``: the named command's (and those extending it), else all of them
    (no command, ``--help``, a misspelt one: the usage lists every command). A command module imports what
    its command needs, so ``glovedrv run`` does not import the estimator's batch tools, the setup wizard, ..."""
    name = next((a for a in argv if not a.startswith("-")), None)  # the top-level options take no value
    if name not in COMMANDS:
        return COMMANDS
    wanted = {name, *EXTENDED_BY.get(name, ())}
    return tuple(c for c in COMMANDS if c in wanted)


def build_parser(commands: Sequence[str] = COMMANDS) -> argparse.ArgumentParser:
    """The command line with the subcommands of ``commands`` (default: every command)."""
    parser = argparse.ArgumentParser(
        prog="glovedrv",
        description="One webcam as a data glove: finger joint angles from the back of the hand.",
    )
    parser.add_argument("--version", action="version", version=f"glovedrv {glovedrv.__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in commands:
        try:
            mod = importlib.import_module(f"glovedrv.cli.cmd_{name}")
        except ModuleNotFoundError as e:
            if e.name == f"glovedrv.cli.cmd_{name}":
                continue  # command not built yet in this checkout
            raise
        mod.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command ``argv`` (default: the process's arguments); returns its exit status."""
    return _main(argv)[0]


def console(argv: Sequence[str] | None = None) -> NoReturn:
    """The console script (``glovedrv``, ``python -m glovedrv``): :func:`main`, then the process ends. A
    command that asks for it (``run``: a daemon holding a large heap, all of it closed by now) ends
    without the interpreter's teardown (:mod:`glovedrv.exiting`)."""
    from glovedrv import exiting

    exiting.running_as_console_script()
    status, _args = _main(argv)
    if exiting.ending_without_teardown():
        exiting.exit_without_teardown(status)
    sys.exit(status)


def _main(argv: Sequence[str] | None) -> tuple[int, argparse.Namespace | None]:
    # everything inside the try: a Ctrl-C while the parser (and the command modules) load ends quietly too
    args: argparse.Namespace | None = None
    try:
        argv = sys.argv[1:] if argv is None else list(argv)
        parser = build_parser(command_modules(argv))
        args = parser.parse_args(argv)
        level = logging.WARNING - 10 * min(args.verbose, 2)
        logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
        if not getattr(args, "func", None):
            parser.print_help()
            return 2, args
        return int(args.func(args) or 0), args
    except GlovedrvError as e:
        if args is None or args.debug:
            raise
        print(f"glovedrv {args.command}: {e}", file=sys.stderr)
        return 2, args
    except KeyboardInterrupt:
        print(f"glovedrv {getattr(args, 'command', None) or ''}: interrupted".replace(" :", ":"), file=sys.stderr)
        return 130, args
    except BrokenPipeError:
        return 0, args
    except Exception as e:  # noqa: BLE001 - last-resort one-line report
        if args is None or args.debug:
            raise
        print(f"glovedrv {args.command}: internal error: {clip(f'{type(e).__name__}: {e}')} (rerun with --debug)",
              file=sys.stderr)
        return 1, args


if __name__ == "__main__":  # pragma: no cover
    console()
