"""Two hands in one daemon: the profiles' checks, and which hand's context a one-hand sink gets.

Each hand has its own profile (``--profile`` given twice: a right and a left one) and its own
pipeline; the front end of each finds its hand by the profile's back-of-hand marker
(``markers.aruco.dictionary`` + ``markers.aruco.id``), so the two must differ (docs/daemon.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from glovedrv.errors import UsageError
from glovedrv.profile.models import HandProfile

MAX_HANDS = 2


def check_hands(hands: Sequence[HandProfile]) -> None:
    """UsageError unless ``hands`` is one profile, or a right and a left one with different markers."""
    if not 1 <= len(hands) <= MAX_HANDS:
        raise UsageError(f"--profile: give one hand profile, or two (a right and a left one); got {len(hands)}")
    if len(hands) == 1:
        return
    a, b = hands
    if a.hand == b.hand:
        raise UsageError(f"--profile: {a.name!r} and {b.name!r} are both {a.hand} hands; two hands need a right "
                         f"and a left profile")
    ma, mb = a.markers.aruco, b.markers.aruco
    if (ma.dictionary, ma.id) == (mb.dictionary, mb.id):
        raise UsageError(f"--profile: {a.name!r} and {b.name!r} both use back-of-hand marker {ma.dictionary} id "
                         f"{ma.id}; set markers.aruco.id of one of them to another id (defaults: right 0, left 1) "
                         f"and print that marker")


def build_sink(url: str, ctxs: Sequence[Any], factory: Callable[[str, Any], Any]) -> Any:
    """The sink for ``url``, built with the first hand's context, or again with the context of the hand it
    serves when it serves only one (``sink.only_hand``: an OpenGloves pipe, a HID device with ``?hand=``)."""
    sink = factory(url, ctxs[0])
    side = getattr(sink, "only_hand", None)
    match = next((c for c in ctxs if c.hand.hand == side), None)
    return factory(url, match) if match is not None and match is not ctxs[0] else sink
