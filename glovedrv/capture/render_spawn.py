"""Starting the synthetic camera's render process (glovedrv.capture.synthetic) before anything heavy is imported.

This module imports nothing but the standard library, so ``glovedrv run --source synthetic...`` can start the
process first thing: the child's interpreter and imports (numpy, OpenCV, pydantic, the renderer: most of its
~1 s start-up) then run while the daemon imports and loads its own. The child waits for its set-up, which the
source sends once it exists (:class:`glovedrv.capture.synthetic._RenderProcess`).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
import threading
from collections.abc import Iterator
from typing import Any

# a render process started by start_render_process, not yet taken by a source: (process, parent's pipe end)
_SPARE: list[tuple[Any, Any]] = []


def _child_main(conn: Any, end_process: bool) -> None:
    """The render process: ignore Ctrl-C (the parent stops it), import the renderer, serve the source."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # also when started off the parent's main thread
    from glovedrv.capture.synthetic import _render_worker

    _render_worker(conn, end_process)


@contextlib.contextmanager
def sigint_ignored() -> Iterator[None]:
    """SIGINT ignored inside the block (main thread only; elsewhere a no-op).

    A child process started meanwhile keeps that disposition across exec, so a Ctrl-C in the
    terminal (sent to the whole process group) does not print a KeyboardInterrupt traceback from
    the child, even while it is still importing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def spawn() -> tuple[Any, Any]:
    """A new render process (spawned, daemonic) waiting for its set-up, and the parent's end of its pipe."""
    mp = multiprocessing.get_context("spawn")  # never fork a process that has threads
    conn, child = mp.Pipe()
    proc = mp.Process(target=_child_main, name="glovedrv-synthetic-render", daemon=True, args=(child, True))
    with sigint_ignored():  # the child inherits "ignore": a Ctrl-C stops the parent, which stops it
        proc.start()
    child.close()
    return proc, conn


def start_render_process() -> None:
    """Start a render process now, before the source exists. The next source rendering in a process takes it
    (:func:`take`); one never taken ends with this process. No-op when one is waiting already."""
    if not _SPARE:
        _SPARE.append(spawn())


def take() -> tuple[Any, Any]:
    """The waiting render process if it is alive (else a new one), with the parent's end of its pipe."""
    spare = _SPARE.pop() if _SPARE else None
    if spare is not None and not spare[0].is_alive():
        spare[1].close()
        spare = None
    return spare or spawn()
