"""A latest-value-wins hand-off slot between two threads.

The producer never blocks: ``put`` replaces an item the consumer has not taken
yet (and counts it as dropped), so a slow consumer sees the newest item instead
of a growing queue of stale ones (the pupil-labs ``deque(maxlen=1)`` habit, with
a condition variable so the consumer can wait with a timeout).
"""

from __future__ import annotations

import threading
from typing import Generic, TypeVar

T = TypeVar("T")


class LatestSlot(Generic[T]):
    """Holds at most one item; ``put`` overwrites, ``take`` waits for one."""

    def __init__(self) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._item: T | None = None
        self._has = False
        self._closed = False
        self.put_count = 0
        self.dropped = 0  # items overwritten before anyone took them

    def put(self, item: T) -> bool:
        """Store ``item``; returns True when it replaced an untaken item (a drop)."""
        with self._cond:
            dropped = self._has
            if dropped:
                self.dropped += 1
            self._item = item
            self._has = True
            self.put_count += 1
            self._cond.notify()
            return dropped

    def take(self, timeout_s: float | None = None) -> T | None:
        """The newest item, waiting up to ``timeout_s``; None on timeout or when closed and empty."""
        with self._cond:
            if not self._has and not self._closed:
                self._cond.wait_for(lambda: self._has or self._closed, timeout_s)
            if not self._has:
                return None
            item, self._item, self._has = self._item, None, False
            return item

    def close(self) -> None:
        """Wake every waiter; an item already stored can still be taken."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed

    def __len__(self) -> int:
        return int(self._has)
