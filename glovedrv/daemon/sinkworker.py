"""One worker thread per sink, fed through a latest-wins slot, with failure isolation.

A sink that blocks only delays itself: the daemon's loop puts each estimate into
every worker's slot and moves on; a worker that is still busy finds only the
newest estimate when it gets back (older ones are counted as ``dropped``).

Estimates are keyed by hand in the slot: with two hands, a busy worker finds each hand's
newest estimate, not only the last one put. A sink that serves one hand (``sink.only_hand``
= ``"left"`` or ``"right"``: an OpenGloves pipe, a HID device given ``?hand=``) is given only
that hand's estimates.

A sink whose ``open`` or ``send`` raises is logged with its name, closed, and
retried after a backoff that doubles from ``backoff_s`` up to ``backoff_max_s``
(estimates in the meantime are ``skipped``); after ``max_failures`` consecutive
failures it is disabled (state ``disabled``): it is then only tried again every
``disabled_retry_s`` (and at a ``reload``), so a device that comes back after a
long outage is picked up again by itself. A success resets the count.

Inline sends: a sink that cannot block (``inline_ok(sink)``: it says ``nonblocking = True``,
as the built-in UDP sink does, whose socket is non-blocking) is sent to directly on the
caller's thread while it is healthy -- no thread hand-off between the estimate and the
datagram (about 0.2-0.5 ms of latency on a busy 2-core machine, tools/bench_daemon.py). Opening,
retrying after a failure and closing stay on the worker thread; a failed inline send hands the
sink back to the worker thread until it works again.

The sink boundary: an estimate with a non-finite number (angle, wrist, confidence) is never sent; it is
counted (``nonfinite`` in the status) and logged as a fault -- a bug upstream, since every stage is meant
to keep its numbers finite. ``sent`` counts what the sink wrote: a sink that keeps its own ``dropped``
counter (a FIFO without a reader, a full pty) and did not write an estimate has it counted in
``sink_dropped`` instead (``dropped`` in the status is both kinds: latest-wins and the sink's own).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from glovedrv.daemon.slot import LatestSlot
from glovedrv.daemon.stats import Window
from glovedrv.interfaces import Sink
from glovedrv.types import Estimate

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SinkPolicy:
    max_failures: int = 5  # consecutive failures before the sink is disabled
    backoff_s: float = 0.5  # first retry delay; doubles each failure
    backoff_max_s: float = 8.0
    disabled_retry_s: float = 30.0  # a disabled sink is still tried this often
    stop_timeout_s: float = 2.0  # how long stop() waits for a blocked send


def estimate_problem(est: Estimate) -> str | None:
    """Why ``est`` must not be sent (a non-finite or mis-shaped number), or None (a few µs: 20 angles)."""
    a = est.angles_deg
    if getattr(a, "shape", None) != (5, 4):
        return f"angles_deg has shape {np.shape(a)}, not (5, 4)"
    if not math.isfinite(float(a.sum())):  # NaN and inf propagate through the sum
        return "non-finite joint angles"
    w = est.wrist
    if w is not None and not math.isfinite(sum((*w.position_mm, *w.rotation_deg))):
        return "a non-finite wrist pose"
    if not math.isfinite(sum(st.confidence for st in est.fingers.values())):
        return "a non-finite confidence"
    return None


def inline_ok(sink: Sink) -> bool:
    """True when the sink says ``nonblocking = True`` (``send`` never blocks), so it may run on the pipeline thread."""
    return bool(getattr(sink, "nonblocking", False))


class SinkWorker:
    """Owns one sink: opens it, sends the newest estimate, isolates its failures, closes it."""

    def __init__(self, sink: Sink, policy: SinkPolicy = SinkPolicy(), *, inline: bool | None = None) -> None:
        self.sink = sink
        self.inline = inline_ok(sink) if inline is None else bool(inline)
        self.inline_sent = 0  # of ``sent``, how many went out on the caller's thread
        self._io = threading.Lock()  # one thread at a time in the sink (inline sends vs the worker)
        self.name = str(getattr(sink, "name", type(sink).__name__))
        self.only_hand: str | None = getattr(sink, "only_hand", None)  # None = every hand
        self.policy = policy
        self.slot: LatestSlot[Estimate] = LatestSlot()
        self.state = "starting"  # starting | ok | backoff | disabled | closed | abandoned
        self.sent = 0  # estimates the sink wrote (not those it held back: its send returned False)
        self.held_back = 0  # estimates the sink did not write (its send returned False: rate cap, device busy)
        self.skipped = 0  # estimates not sent because the sink was in backoff
        self.opened_ever = False
        self.nonfinite = 0  # estimates refused at the sink boundary (a fault upstream)
        self.sink_dropped = 0  # estimates the sink took but did not write (its own ``dropped`` counter moved)
        self.failures = 0
        self.consecutive = 0
        self.failing_since_ns = 0  # monotonic time of the first failure since the last success (0 = healthy)
        self.last_error = ""
        self.send_ms = Window()
        self.latency_ms = Window()  # capture timestamp -> send() returned
        self._opened = False
        self._retry_at_ns = 0
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"glovedrv-sink[{self.name}]", daemon=True)

    @property
    def dropped(self) -> int:
        return self.slot.dropped

    def start(self) -> None:
        self._thread.start()

    def submit(self, estimate: Estimate) -> None:
        """Hand the newest estimate to the worker (or send it now, inline); never blocks."""
        if self.state in ("closed", "abandoned") or (self.only_hand is not None and estimate.hand != self.only_hand):
            return
        problem = estimate_problem(estimate)
        if problem is not None:
            self.nonfinite += 1
            if self.nonfinite == 1 or self.nonfinite % 1000 == 0:
                log.error("sink %s: estimate %d not sent: %s (%d refused so far; a fault upstream)", self.name,
                          estimate.seq, problem, self.nonfinite)
            return
        if self.inline and self.state == "ok" and self._opened and not self._stopping.is_set() \
                and self._io.acquire(blocking=False):
            try:
                if self.state == "ok" and self._opened:
                    if self._deliver(estimate):
                        self.inline_sent += 1
                    return
            finally:
                self._io.release()
        self.slot.put(estimate, estimate.hand)

    def stop(self) -> None:
        """Send what is pending (flush), close the sink, join; abandon a sink blocked past the timeout."""
        self._stopping.set()
        self.slot.close()
        if self._thread.is_alive():
            self._thread.join(self.policy.stop_timeout_s)
        if self._thread.is_alive():
            self.state = "abandoned"
            log.warning("sink %s: still blocked after %.1f s at shutdown; abandoned", self.name,
                        self.policy.stop_timeout_s)
            return
        self.state = "closed" if self.state != "disabled" else "disabled"

    def _fail(self, what: str, e: BaseException) -> None:
        self.failures += 1
        self.consecutive += 1
        if not self.failing_since_ns:
            self.failing_since_ns = time.monotonic_ns()
        self.last_error = f"{what}: {type(e).__name__}: {e}".splitlines()[0]
        self._close_quietly()
        if self.consecutive >= self.policy.max_failures:
            self._retry_at_ns = time.monotonic_ns() + int(self.policy.disabled_retry_s * 1e9)
            if self.state != "disabled":
                log.error("sink %s: disabled after %d failures in a row (last: %s); retried every %.0f s, "
                          "or at once by `glovedrv status --reload`", self.name, self.consecutive,
                          self.last_error, self.policy.disabled_retry_s)
            else:
                log.debug("sink %s: still failing (%s)", self.name, self.last_error)
            self.state = "disabled"
            return
        delay = min(self.policy.backoff_s * 2 ** (self.consecutive - 1), self.policy.backoff_max_s)
        self._retry_at_ns = time.monotonic_ns() + int(delay * 1e9)
        self.state = "backoff"
        log.warning("sink %s: %s (failure %d/%d, retrying in %.1f s)", self.name, self.last_error,
                    self.consecutive, self.policy.max_failures, delay)

    def _close_quietly(self) -> None:
        if self._opened:
            self._opened = False
            try:
                self.sink.close()
            except Exception as e:  # noqa: BLE001
                log.debug("sink %s: close raised %s", self.name, e)

    def _run(self) -> None:
        try:
            while True:
                est = self.slot.take(0.25)
                if est is None:
                    if self._stopping.is_set():
                        return
                    continue
                if self.state in ("backoff", "disabled") and time.monotonic_ns() < self._retry_at_ns:
                    self.skipped += 1
                    continue
                with self._io:
                    if not self._opened:
                        try:
                            self.sink.open()
                        except Exception as e:  # noqa: BLE001
                            self._fail("open", e)
                            continue
                        self._opened = self.opened_ever = True
                    self._deliver(est)
        finally:
            with self._io:
                self._close_quietly()

    def _deliver(self, est: Estimate) -> bool:
        """Send one estimate to the open sink (caller holds ``_io``); True when the sink wrote it.

        Failures go to :meth:`_fail`; a ``send`` that returns False held the estimate back (its rate cap).
        """
        t0 = time.monotonic_ns()
        dropped_before = _own_dropped(self.sink)
        try:
            wrote = self.sink.send(est) is not False
        except Exception as e:  # noqa: BLE001
            self._fail("send", e)
            return False
        t1 = time.monotonic_ns()
        if not wrote:
            self.held_back += 1
        elif _own_dropped(self.sink) > dropped_before:  # taken, not written: not "sent", not a failure either
            self.sink_dropped += 1
            wrote = False
        else:
            self.sent += 1
        if self.state == "disabled":
            log.warning("sink %s: working again after %d failures", self.name, self.consecutive)
        self.consecutive = 0
        self.failing_since_ns = 0
        self.state = "ok"
        self.send_ms.add((t1 - t0) / 1e6)
        if wrote:
            self.latency_ms.add((t1 - est.timestamp_ns) / 1e6)
        return wrote

    def never_opened(self) -> bool:
        """True when every attempt to open the sink failed (it never carried an estimate)."""
        return not self.opened_ever and self.failures > 0

    def status(self) -> dict:
        return {"name": self.name, "state": self.state, "sent": self.sent, "held_back": self.held_back,
                "inline": self.inline_sent,
                "dropped": self.dropped + self.sink_dropped, "sink_dropped": self.sink_dropped,
                "nonfinite": self.nonfinite, "skipped": self.skipped, "failures": self.failures,
                "last_error": self.last_error,
                "send_ms": self.send_ms.summary(), "latency_ms": self.latency_ms.summary()}


def _own_dropped(sink: Sink) -> int:
    """The sink's own count of estimates it could not write (0 for a sink that keeps none)."""
    n = getattr(sink, "dropped", 0)
    return n if isinstance(n, int) else 0
