"""A block of text lines that redraws in place on a terminal, with log lines printed above it.

:class:`LiveBlock` is what ``--sink console:`` and ``glovedrv listen`` draw with. On a
terminal, :meth:`LiveBlock.show` moves the cursor back up over the previous block and
overwrites it (each line cut to the terminal width, so the line count stays right); every
other output (a pipe, a file) gets the lines appended as they are, with no control codes.

While a block is on screen, log records written by the root logger's stream handlers to the
same terminal would land inside it and scroll it apart; :meth:`LiveBlock.hold_logs` routes
them through the block instead: the block is erased, the record printed, the block drawn
again below it.
"""

from __future__ import annotations

import contextlib
import logging
import shutil
import threading
from collections.abc import Iterator, Sequence
from typing import IO

ERASE_LINE = "\x1b[K"
ERASE_DOWN = "\x1b[J"


def _is_tty(stream: IO[str]) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class LiveBlock:
    """Lines shown in place (terminal) or appended (anything else) on ``out``."""

    def __init__(self, out: IO[str], *, tty: bool | None = None) -> None:
        self.out = out
        self.tty = _is_tty(out) if tty is None else tty
        self._lines: list[str] = []
        self._drawn = 0  # lines of the block now on screen (0: none, the cursor is on a fresh line)
        self._lock = threading.RLock()

    def show(self, lines: Sequence[str]) -> None:
        """Draw ``lines``: over the previous block on a terminal, else appended."""
        with self._lock:
            if not self.tty:
                self.out.write("\n".join(lines) + "\n")
                self.out.flush()
                return
            self._lines = self._fit(lines)
            self._draw(erase=True)

    def _fit(self, lines: Sequence[str]) -> list[str]:
        width = max(shutil.get_terminal_size((120, 24)).columns - 1, 10)
        return [line[:width] for line in lines]

    def _draw(self, *, erase: bool) -> None:
        parts = []
        if erase and self._drawn:
            parts.append(f"\x1b[{self._drawn}F")  # to the start of the block's first line
        parts.extend(line + ERASE_LINE + "\n" for line in self._lines)
        parts.append(ERASE_DOWN)  # a shorter block than the last one leaves nothing behind
        self.out.write("".join(parts))
        self.out.flush()
        self._drawn = len(self._lines)

    def write_above(self, text: str, stream: IO[str]) -> None:
        """Write ``text`` (e.g. a log record) to ``stream`` above the block, then draw the block again."""
        with self._lock:
            if self._drawn:
                self.out.write(f"\x1b[{self._drawn}F{ERASE_DOWN}")
                self.out.flush()
                self._drawn = 0
            stream.write(text)
            stream.flush()
            if self._lines:
                self._draw(erase=False)

    @contextlib.contextmanager
    def hold_logs(self) -> Iterator[None]:
        """Inside the block, log records bound for this terminal are printed above the block."""
        if not self.tty:
            yield
            return
        swapped: list[tuple[logging.StreamHandler[IO[str]], IO[str]]] = []
        for h in logging.getLogger().handlers:
            if isinstance(h, logging.StreamHandler) and not isinstance(h, logging.FileHandler) \
                    and _is_tty(h.stream):
                swapped.append((h, h.stream))
                h.setStream(_Above(self, h.stream))  # type: ignore[arg-type]
        try:
            yield
        finally:
            for h, stream in swapped:
                h.setStream(stream)

    def close(self) -> None:
        """Leave the last block on screen; the cursor stays below it."""
        with self._lock:
            self._lines = []
            self._drawn = 0


class _Above:
    """A stream that writes through :meth:`LiveBlock.write_above` (for a logging handler)."""

    def __init__(self, block: LiveBlock, real: IO[str]) -> None:
        self._block, self._real = block, real

    def write(self, text: str) -> int:
        self._block.write_above(text, self._real)
        return len(text)

    def flush(self) -> None:
        self._real.flush()

    def isatty(self) -> bool:
        return True
