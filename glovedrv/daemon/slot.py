"""A latest-value-wins hand-off slot between two threads.

The producer never blocks: ``put`` replaces an item the consumer has not taken
yet (and counts it as dropped), so a slow consumer sees the newest item instead
of a growing queue of stale ones (the pupil-labs ``deque(maxlen=1)`` habit, with
a condition variable so the consumer can wait with a timeout).

Items may carry a key (a sink worker's estimates are keyed by hand): the slot then holds
the newest item per key, and ``take`` hands them out in the order their keys were filled,
so with two hands a slow consumer still gets each hand's newest estimate.
"""

from __future__ import annotations

import threading
from collections.abc import Hashable
from typing import Generic, TypeVar

T = TypeVar("T")


class LatestSlot(Generic[T]):
    """Holds at most one item per key; ``put`` overwrites that key's item, ``take`` waits for one."""

    def __init__(self) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._items: dict[Hashable, T] = {}  # insertion order = the order ``take`` hands them out
        self._closed = False
        self.put_count = 0
        self.dropped = 0  # items overwritten before anyone took them

    def put(self, item: T, key: Hashable = None) -> bool:
        """Store ``item`` under ``key``; returns True when it replaced an untaken item of that key (a drop)."""
        with self._cond:
            items = self._items
            dropped = key in items
            if dropped:
                self.dropped += 1
                del items[key]  # the newest goes last: another key's older item is handed out first
            items[key] = item
            self.put_count += 1
            self._cond.notify()
            return dropped

    def take(self, timeout_s: float | None = None) -> T | None:
        """The newest item (of the key filled first), waiting up to ``timeout_s``; None on timeout or when
        closed and empty."""
        with self._cond:
            items = self._items
            if not items and not self._closed:
                self._cond.wait_for(lambda: bool(items) or self._closed, timeout_s)
            if not items:
                return None
            return items.pop(next(iter(items)))

    def close(self) -> None:
        """Wake every waiter; an item already stored can still be taken."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed

    def __len__(self) -> int:
        return len(self._items)
