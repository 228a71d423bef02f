"""Test helper: collect a glovedrv.client Receiver's datagrams on a thread while a daemon runs."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

from glovedrv.client import Datagram, Receiver


@contextlib.contextmanager
def collecting(rx: Receiver) -> Iterator[list[Datagram]]:
    """Yields the list the datagrams arrive in; on exit the collecting thread is stopped and joined."""
    got: list[Datagram] = []
    stop = threading.Event()

    def collect() -> None:
        while not stop.is_set():
            d = rx.recv(0.05)
            if d is not None:
                got.append(d)

    t = threading.Thread(target=collect, daemon=True)
    t.start()
    try:
        yield got
    finally:
        stop.set()
        t.join()
