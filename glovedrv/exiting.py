"""Ending the daemon's process without the interpreter's teardown of its heap.

An estimator daemon holds ~600 MiB of posture models, k-d trees and tables. Once it has stopped
(sinks flushed and closed, source, control socket and log handlers closed), a normal interpreter
exit still walks and frees that heap object by object and module by module: on a heavily loaded
machine that took up to 5 s *after* the daemon had logged "stopped". :func:`exit_without_teardown`
runs what must run at exit and then ends the process with ``os._exit``: the kernel hands the memory
back at once.

What still runs, in order: non-daemon threads are joined (bounded: a normal exit would wait for
them forever), the ``atexit`` handlers (``logging.shutdown`` flushes and closes every handler,
``multiprocessing`` ends and joins its child processes, the posture strategy stops loads in
progress), then stdout and stderr are flushed. Only the console script (``glovedrv`` /
``python -m glovedrv``) ends this way, and only for commands that ask for it (``run``); calling
:func:`glovedrv.cli.main.main` as a function returns as before.
"""

from __future__ import annotations

import atexit
import gc
import logging
import os
import sys
import threading
import time
from typing import NoReturn

log = logging.getLogger(__name__)

THREAD_JOIN_S = 2.0  # how long non-daemon threads still running get, in all, to end

_state = {"console": False, "ending": False, "now": False}
_kept: list[object] = []


def running_as_console_script() -> None:
    """Said by the console script before it runs the command (a command called in-process is not)."""
    _state["console"] = True


def end_without_teardown_after_this_command() -> None:
    """Said by a command that ends with :func:`exit_without_teardown` (``glovedrv run``); only takes
    effect in the console script."""
    if _state["console"]:
        _state["ending"] = True


def ending_without_teardown() -> bool:
    """Whether this process is to end with :func:`exit_without_teardown` once its command returns."""
    return _state["ending"]


def exiting_without_teardown() -> bool:
    """Whether the exit handlers are being run by :func:`exit_without_teardown` (one need not wait for
    daemon threads then: ``os._exit`` follows, no interpreter finalisation they could crash in)."""
    return _state["now"]


def keep_until_exit(*objects: object) -> None:
    """Keep ``objects`` referenced until the process ends, when it ends without teardown: a command's
    last references to a large heap (a daemon's models, trees, tables) would otherwise be dropped when it
    returns, and freeing them object by object costs what the exit saves. Otherwise nothing is kept."""
    if _state["ending"]:
        _kept.extend(objects)


def exit_without_teardown(status: int) -> NoReturn:
    """Run the exit handlers, flush the standard streams and end the process with ``status`` (0-255)."""
    gc.disable()  # no collection walks the big heap from here on (it is handed back whole)
    _state["now"] = True
    _join_threads(THREAD_JOIN_S)
    try:
        run_exit_handlers()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError, AttributeError):  # a closed pipe or stream: nothing more to say there
                pass
        os._exit(status & 0xFF)


def run_exit_handlers() -> None:
    """The ``atexit`` handlers, as the interpreter would run them at exit (last registered first)."""
    run = getattr(atexit, "_run_exitfuncs", None)
    if run is not None:
        run()
    else:  # an interpreter without it: at least the log handlers are flushed and closed
        logging.shutdown()


def _join_threads(bound_s: float) -> None:
    end = time.monotonic() + bound_s
    me = threading.current_thread()
    for t in threading.enumerate():
        if t is me or t.daemon or not t.is_alive():
            continue
        t.join(max(0.0, end - time.monotonic()))
        if t.is_alive():
            log.warning("thread %s still running at exit: abandoned", t.name)
